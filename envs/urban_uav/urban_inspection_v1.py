"""PettingZoo-style module of the urban inspection task, version 1 (the learnable version).

The same city, UAVs, limits, airspace and formation as version 0, with four settings changed
(:data:`SETTINGS`; every other :class:`~urban_uav.config.EnvConfig` field is still a keyword):

- the third action is a **commanded altitude**: ``[-1, 1]`` onto ``[30, 190]`` m, tracked within the
  +-30 deg flight-path limit by :class:`~urban_uav.dynamics.AltitudeHold` (climb rate 0.5 m/s per
  metre of error, no overshoot), so any constant action keeps every UAV between floor and ceiling;
- a **team cost** on the leader's lack of progress (``team`` in :data:`REWARD_WEIGHTS`): every agent
  pays 0.2 per step while the leader hovers, so hovering no longer beats flying to the target;
- **smaller per-step weights**, so ``REWARD_WEIGHTS.max_gamma()`` is 0.9909: crashing never pays at
  gamma 0.99 either;
- **saturating relative vectors** ``v / (|v| + 100 m)`` in the observation: the +-30 m formation
  tolerance spans 0.23 and the 50 m target sphere 0.33 of a unit instead of 0.015 and 0.025.

``progress_shaping="potential"`` (with ``shaping_gamma`` = the learner's gamma) swaps the leader's
clipped progress term for potential-based shaping, which leaves the best policy unchanged.
``speed_control="speed"`` makes the first action a commanded speed (``[-1, 1]`` onto ``[0, 18]`` m/s, tracked
within the acceleration bound by :class:`~urban_uav.dynamics.SpeedHold`) instead of an acceleration, so that a
constant action is a cruise speed rather than a brake to a standstill.
``formation_cost="saturating"`` swaps the followers' capped formation cost (flat once a follower is more than
``2 d_form`` from the leader) for ``-w x / (1 + x)``, which keeps a slope at any distance;
``formation_cost="closing"`` for the follower's own version of the team cost: ``w / 2`` per step outside the
formation tolerance unless it closes in on ``d_form`` (nothing at the top closing rate, ``w`` falling away at it),
nothing within the tolerance.

``parallel_env(**kwargs)`` builds the ParallelEnv, ``env(**kwargs)`` its AEC form. A
``reward_weights`` dict overrides single fields of :data:`REWARD_WEIGHTS`; a
:class:`~urban_uav.rewards.RewardWeights` instance replaces them all (start from
``dataclasses.replace(REWARD_WEIGHTS, ...)``).
"""

from __future__ import annotations

from dataclasses import asdict

from urban_uav.rewards import RewardWeights
from urban_uav.urban_inspection import UrbanInspectionEnv, aec_factories

__all__ = ["REWARD_WEIGHTS", "SETTINGS", "UrbanInspectionV1Env", "env", "parallel_env", "raw_env"]

#: Reward weights of task v1 (per-step bound 0.91, so ``max_gamma()`` = 0.9909).
REWARD_WEIGHTS = RewardWeights(boundary=0.1, obstacle=0.1, target=0.2, formation=0.15, velocity=0.1, team=0.4)

#: The settings in which task v1 differs from v0 (besides :data:`REWARD_WEIGHTS`).
SETTINGS = {
    "altitude_control": "altitude",
    "altitude_command": (30.0, 190.0),
    "altitude_gain": 0.5,
    "relative_scale": 100.0,
}


class UrbanInspectionV1Env(UrbanInspectionEnv):
    """:class:`~urban_uav.urban_inspection.UrbanInspectionEnv` with task v1's settings as defaults.

    :param kwargs: any field of :class:`~urban_uav.config.EnvConfig`; ``reward_weights`` as a dict
        overrides single fields of :data:`REWARD_WEIGHTS`.
    """

    metadata = {**UrbanInspectionEnv.metadata, "name": "urban_inspection_v1"}
    #: The task version's settings (a later version's class overrides them).
    settings = SETTINGS

    def __init__(self, **kwargs) -> None:
        weights = kwargs.pop("reward_weights", None)
        if weights is None:
            weights = REWARD_WEIGHTS
        elif isinstance(weights, dict):
            # coerce names unknown keys; the merge keeps v1's value for every field not given.
            weights = RewardWeights.coerce({**asdict(REWARD_WEIGHTS), **weights})
        super().__init__(**{**self.settings, **kwargs, "reward_weights": weights})


def parallel_env(**kwargs) -> UrbanInspectionV1Env:
    """Task v1 as a :class:`pettingzoo.ParallelEnv`.

    :param kwargs: env settings, e.g. ``n_followers=2, render_mode=None``.
    """
    return UrbanInspectionV1Env(**kwargs)


raw_env, env = aec_factories(parallel_env)
