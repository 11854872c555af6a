"""rl_zoo3's own tools on the zoo's runs: ``enjoy``, ``record_video`` and ``plots.all_plots``.

A run that ``zoo/train.py`` trained has rl_zoo3's layout (``<log>/<algo>/<env>_<id>/<env>.zip``,
``evaluations.npz``, ``<env>/config.yml``, ``<env>/args.yml``), so::

    python -m rl_zoo3.plots.all_plots -a pemaddpg -e urban_inspection_v2 -f logs --no-display -k successes
    python -m pemaddpg_zoo.enjoy --algo pemaddpg --env urban_inspection_v2 -f logs --exp-id 1 -n 1000
    python -m pemaddpg_zoo.record_video --algo pemaddpg --env urban_inspection_v2 -f logs --exp-id 1 -n 1000

``enjoy`` and ``record_video`` check ``--algo`` against rl_zoo3's ``ALGOS`` before any ``--gym-packages``
module loads, so the two shims register first (:func:`register`), then run rl_zoo3's. They play the stacked
algorithms (PE-MADDPG, MADDPG and its variants) on the stacked task (observations ``(n_agents, obs_dim)``);
the agents-as-envs baselines (``ddpg``, ``mappo``) need ``zoo/evaluate.py``.
"""

from __future__ import annotations

import functools
import runpy
import sys

import gymnasium as gym

from pemaddpg_zoo.registry import ALGOS, ENVS, get_env_factory

#: The zoo's algorithms rl_zoo3's tools can play: those on the stacked env.
STACKED_ALGOS = tuple(name for name, spec in ALGOS.items() if spec.env_kind == "stacked")


def make_stacked_env(env_id: str, **env_kwargs) -> gym.Env:
    """
    The gymnasium env behind the id ``env_id``: the zoo's PettingZoo parallel env through the stacked adapter.

    :param env_id: a name of :data:`~pemaddpg_zoo.registry.ENVS`
    :param env_kwargs: the env's settings (the run's ``env_kwargs``, ``render_mode``)
    """
    from sb3_pemaddpg import ParallelEnvToGymEnv

    return ParallelEnvToGymEnv(get_env_factory(env_id)(**env_kwargs))


def register() -> None:
    """Add the stacked algorithms to rl_zoo3's ``ALGOS`` and the zoo's envs to gymnasium's registry (idempotent)."""
    import rl_zoo3.utils

    # rl_zoo3.enjoy and rl_zoo3.record_video hold the same dict.
    rl_zoo3.utils.ALGOS.update({name: ALGOS[name].cls for name in STACKED_ALGOS})
    for env_id in ENVS:
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=functools.partial(make_stacked_env, env_id))


def run_rl_zoo3_module(module: str, argv: list[str] | None = None) -> None:
    """
    Register, then run one of rl_zoo3's scripts on ``argv`` (default: the command line).

    :param module: ``"rl_zoo3.enjoy"`` or ``"rl_zoo3.record_video"``
    :param argv: the script's arguments
    """
    register()
    sys.argv = [module, *(sys.argv[1:] if argv is None else argv)]
    runpy.run_module(module, run_name="__main__", alter_sys=True)
