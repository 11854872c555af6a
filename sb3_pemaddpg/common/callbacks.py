"""Callbacks of the multi-agent algorithms."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.callbacks import StopTrainingOnMaxEpisodes

__all__ = ["StopTrainingOnTotalEpisodes"]


class StopTrainingOnTotalEpisodes(StopTrainingOnMaxEpisodes):
    """
    Stop training after ``max_episodes`` episodes in total over all env copies (SB3's
    ``StopTrainingOnMaxEpisodes`` allows ``max_episodes`` per copy).

    :param max_episodes: the total number of episodes
    :param verbose: verbosity level
    """

    def _init_callback(self) -> None:
        self._total_max_episodes = self.max_episodes

    def _on_step(self) -> bool:
        continue_training = super()._on_step()
        if not continue_training:
            # SB3 returns from the rollout before counting the episodes that ended on this step: count them,
            # so that a later `learn(reset_num_timesteps=False)` knows how much of the budget is spent.
            self.model._episode_num += int(np.sum(self.locals["dones"]))
        return continue_training
