"""rl-baselines3-zoo's own ``train()`` on PE-MADDPG and MADDPG: the path for an rl_zoo3 user.

    python -m pemaddpg_zoo.rl_zoo3_train --algo pemaddpg --env urban_inspection_v1 -n 5000 -f logs_rlzoo

registers ``pemaddpg`` and ``maddpg`` in rl_zoo3's ``ALGOS`` and each env of the zoo (``urban_inspection_v0``,
``urban_inspection_v1``) as a gymnasium id whose env is the stacked adapter (observations ``(n_agents,
obs_dim)``), then runs ``rl_zoo3.train.train()`` with every rl_zoo3 flag (``--eval-freq``, ``--save-freq``,
``-optimize`` with rl_zoo3's own search, ...). Without ``--conf-file`` the hyperparameters are this
repository's ``hyperparams/<algo>.yml`` (rl_zoo3 would look in its own package, which has none).

Plain ``python -m rl_zoo3.train --algo pemaddpg --gym-packages pemaddpg_zoo.rl_zoo3_train`` cannot work:
rl_zoo3 builds the ``--algo`` choices from ``ALGOS`` before it imports the ``--gym-packages``, so it rejects
``pemaddpg`` before the registration runs. The agents-as-envs baselines (ddpg, mappo) and the MADDPG ablation
variants need the zoo's own env building: use ``python zoo/train.py`` for them.
"""

from __future__ import annotations

import argparse
import functools
import sys
from typing import Any

import gymnasium as gym

from pemaddpg_zoo.hyperparams import HYPERPARAMS_DIR
from pemaddpg_zoo.registry import ENVS, get_env_factory

#: The algorithms rl_zoo3's ``train()`` can build as they are (stacked envs, no fixed variant settings).
RL_ZOO3_ALGOS = ("pemaddpg", "maddpg")


def make_stacked_env(env_id: str, **env_kwargs: Any) -> gym.Env:
    """
    The gymnasium env behind the id ``env_id``: the PettingZoo parallel env of the zoo's ``env_id`` through
    the stacked adapter.

    :param env_id: a name of :data:`~pemaddpg_zoo.registry.ENVS`
    :param env_kwargs: the env's settings (rl_zoo3's ``--env-kwargs`` and the YAML's ``env_kwargs``)
    """
    from sb3_pemaddpg import ParallelEnvToGymEnv

    return ParallelEnvToGymEnv(get_env_factory(env_id)(**env_kwargs))


def register() -> None:
    """Add PE-MADDPG and MADDPG to rl_zoo3's ``ALGOS`` and the zoo's envs to gymnasium's registry (idempotent)."""
    import rl_zoo3.utils

    from sb3_pemaddpg import MADDPG, PEMADDPG

    rl_zoo3.utils.ALGOS.update(pemaddpg=PEMADDPG, maddpg=MADDPG)  # rl_zoo3.train holds the same dict
    for env_id in ENVS:
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=functools.partial(make_stacked_env, env_id))


def with_default_conf_file(argv: list[str]) -> list[str]:
    """``argv`` with ``--conf-file hyperparams/<algo>.yml`` added when it names no conf file."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("-conf", "--conf-file", default=None)
    known, _ = parser.parse_known_args(argv)
    if known.conf_file is not None or known.algo not in RL_ZOO3_ALGOS:
        return argv
    return [*argv, "--conf-file", str(HYPERPARAMS_DIR / f"{known.algo}.yml")]


def main(argv: list[str] | None = None) -> None:
    """Register, then run rl_zoo3's ``train()`` on ``argv`` (default: the command line)."""
    import rl_zoo3.train

    register()
    sys.argv = [sys.argv[0], *with_default_conf_file(sys.argv[1:] if argv is None else argv)]
    rl_zoo3.train.train()


if __name__ == "__main__":
    main()
