"""The ``ddpg`` baseline: independent DDPG learners with shared parameters on the agents-as-envs VecEnv."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv
from stable_baselines3 import DDPG
from stable_baselines3.common.noise import NormalActionNoise

from sb3_pemaddpg.common.agents_as_envs import make_agents_vec_env

__all__ = ["make_ddpg_baseline"]


def make_ddpg_baseline(
    env_fn: Callable[[], ParallelEnv],
    n_copies: int = 1,
    seed: int | None = None,
    *,
    agent_id: bool = False,
    **ddpg_kwargs: Any,
) -> DDPG:
    """
    The ``ddpg`` baseline: SB3's ``DDPG`` on the agents-as-envs VecEnv, i.e. independent DDPG learners
    with shared parameters (an agent's role flag or, with ``agent_id=True``, a one-hot id in its
    observation tells the agents apart).

    Defaults (any can be overridden through ``ddpg_kwargs``): Gaussian action noise of standard deviation
    0.2 (in SB3's scaled action space ``[-1, 1]``), actor and critic ``net_arch=[256, 256]`` and learning
    rate ``1e-4``. SB3's DDPG has one learning rate for actor and critic, so a paper setting with two
    different rates cannot be reproduced exactly; pass a schedule or another value to change both.

    :param env_fn: a function with no argument that returns a new ``ParallelEnv``
    :param n_copies: the number of env copies
    :param seed: seed of the envs (copy ``i``: ``seed + i``) and of the model
    :param agent_id: append a one-hot agent id to each observation
    :param ddpg_kwargs: keyword arguments of ``DDPG`` (``policy`` defaults to ``"MlpPolicy"``)
    :return: the DDPG model, ready to ``learn``
    """
    env = make_agents_vec_env(env_fn, n_copies=n_copies, seed=seed, agent_id=agent_id)
    assert isinstance(env.action_space, spaces.Box)  # the agents' common action Box
    n_actions = env.action_space.shape[0]
    kwargs: dict[str, Any] = dict(
        policy="MlpPolicy",
        learning_rate=1e-4,
        action_noise=NormalActionNoise(mean=np.zeros(n_actions), sigma=0.2 * np.ones(n_actions)),
        policy_kwargs=dict(net_arch=[256, 256]),
        seed=seed,
    )
    kwargs.update(ddpg_kwargs)
    return DDPG(env=env, **kwargs)
