"""The zoo's registries: which algorithms (``--algo``) and envs (``--env``) it knows, and the VecEnvs they
train and are evaluated on (stacked or agents-as-envs, each copy in SB3's Monitor): an algorithm's entry says
how its env is built.
"""

from __future__ import annotations

import functools
import importlib
import multiprocessing
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pettingzoo.utils.env import ParallelEnv
from stable_baselines3 import DDPG
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from sb3_pemaddpg import MADDPG, PEMADDPG, make_stacked_vec_env
from sb3_pemaddpg.common.agents_as_envs import make_agents_vec_env
from sb3_pemaddpg.mappo import MAPPO


@dataclass(frozen=True)
class AlgoSpec:
    """
    How the zoo trains one ``--algo``.

    :param cls: the SB3 algorithm class
    :param env_kind: ``"stacked"`` (one sub-env per env copy, obs ``(n_agents, obs_dim)``) or ``"agents"``
        (agents-as-envs: one sub-env per agent, obs ``[local obs, one-hot id, state]``)
    :param fixed_kwargs: constructor settings that define the variant (the hyperparameters may not change them)
    :param agent_id: agents-as-envs: append a one-hot agent id to each observation
    :param global_state: agents-as-envs: append the env's ``state()`` to each observation
    :param default_noise: ``(noise_type, noise_std)`` used when the hyperparameters give no ``noise_type``
    """

    cls: type[BaseAlgorithm]
    env_kind: str = "stacked"
    fixed_kwargs: dict[str, Any] = field(default_factory=dict)
    agent_id: bool = False
    global_state: bool = False
    default_noise: tuple[str, float] | None = None


ALGOS: dict[str, AlgoSpec] = {
    "pemaddpg": AlgoSpec(PEMADDPG),
    "maddpg": AlgoSpec(MADDPG),
    # The ablation variants: MADDPG with one PE-MADDPG module switched back on.
    "maddpg_per": AlgoSpec(MADDPG, fixed_kwargs=dict(prioritized_replay=True)),
    "maddpg_noise": AlgoSpec(MADDPG, fixed_kwargs=dict(adaptive_noise=True)),
    "maddpg_attention": AlgoSpec(MADDPG, fixed_kwargs=dict(policy="AttentionPolicy")),
    # Independent learners with shared parameters (the role flag of the observation tells them apart).
    "ddpg": AlgoSpec(DDPG, env_kind="agents", default_noise=("normal", 0.2)),
    "mappo": AlgoSpec(MAPPO, env_kind="agents", agent_id=True, global_state=True),
}

#: Env ids the zoo knows by name; any other id must be ``module:factory`` (a PettingZoo parallel env factory).
ENVS: dict[str, str] = {
    "urban_inspection_v0": "urban_uav.urban_inspection_v0:parallel_env",
    "urban_inspection_v1": "urban_uav.urban_inspection_v1:parallel_env",
    "urban_inspection_v2": "urban_uav.urban_inspection_v2:parallel_env",
    "urban_inspection_v3": "urban_uav.urban_inspection_v3:parallel_env",
}
#: The task of ``train.py``, ``evaluate.py`` and the exports without ``--env``: the version PE-MADDPG learns
#: (``compare.py`` and ``sensitivity.py`` keep v0, the task of their committed studies).
DEFAULT_ENV = "urban_inspection_v2"


def scripted_planner(env_fn: Callable[[], ParallelEnv]) -> Any:
    """
    ``urban_uav.ScriptedPlanner`` for the env ``env_fn`` builds (its settings, task version included): the
    classical baseline of the evaluations and the demonstrator of ``train.py --warm-start planner``.

    :param env_fn: builds one PettingZoo parallel env
    :return: the planner (SB3's ``predict`` on stacked observations)
    :raises ValueError: for an env that is not an ``urban_uav`` task
    """
    from urban_uav import EnvConfig, ScriptedPlanner

    env = env_fn()
    try:
        if not isinstance(getattr(env.unwrapped, "config", None), EnvConfig):
            name = type(env.unwrapped).__name__
            raise ValueError(f"The scripted planner flies the urban_uav tasks only, not {name}: no demonstrator.")
        return ScriptedPlanner(env)
    finally:
        env.close()


#: Demonstrators of ``train.py --warm-start``: name -> function of the env factory.
DEMONSTRATORS: dict[str, Callable[[Callable[[], ParallelEnv]], Any]] = {"planner": scripted_planner}


def get_algo(algo: str) -> AlgoSpec:
    """
    :param algo: an ``--algo`` name
    :return: its registry entry
    """
    if algo not in ALGOS:
        raise ValueError(f"Unknown algo {algo!r}; choose one of {sorted(ALGOS)}.")
    return ALGOS[algo]


def env_name(env_id: str) -> str:
    """The env id as it appears in folder and file names (``module:factory`` ids contain a colon)."""
    return env_id.replace(":", "-").replace("/", "-")


def get_env_factory(env_id: str) -> Callable[..., ParallelEnv]:
    """
    :param env_id: a name of :data:`ENVS` or ``module:factory``
    :return: the function that builds the PettingZoo parallel env from keyword arguments
    """
    target = ENVS.get(env_id, env_id)
    if ":" not in target:
        raise ValueError(
            f"Unknown env id {env_id!r}; use one of {sorted(ENVS)} or 'module:factory' for any PettingZoo "
            "parallel env (e.g. 'mpe2.simple_spread_v4:parallel_env')."
        )
    module_name, factory_name = target.split(":", 1)
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(f"Env id {env_id!r}: cannot import module {module_name!r} ({error}).") from error
    factory = getattr(module, factory_name, None)
    if not callable(factory):
        raise ValueError(f"Env id {env_id!r}: module {module_name!r} has no callable {factory_name!r}.")
    return factory


def make_env_fn(env_id: str, env_kwargs: dict[str, Any] | None = None) -> Callable[[], ParallelEnv]:
    """
    :param env_id: a name of :data:`ENVS` or ``module:factory``
    :param env_kwargs: keyword arguments of the factory
    :return: a function with no argument that builds a new env (picklable, for ``SubprocVecEnv``)
    """
    return functools.partial(get_env_factory(env_id), **(env_kwargs or {}))


def make_vec_env_for(
    spec: AlgoSpec,
    env_fn: Callable[[], ParallelEnv],
    n_envs: int = 1,
    seed: int | None = None,
    vec_env_cls: type[VecEnv] | None = None,
    monitor_dir: str | None = None,
) -> VecEnv:
    """
    The VecEnv an algorithm trains or is evaluated on, every copy wrapped in SB3's (Vec)Monitor.

    :param spec: the algorithm's registry entry
    :param env_fn: builds one PettingZoo parallel env
    :param n_envs: env copies (agents-as-envs: ``num_envs = n_envs * n_agents``)
    :param seed: seed of the first copy (copy ``i``: ``seed + i``)
    :param vec_env_cls: ``DummyVecEnv`` or ``SubprocVecEnv`` (stacked algorithms only; the agents-as-envs
        VecEnv steps its copies in-process)
    :param monitor_dir: folder of the Monitor CSV files (``None``: none written)
    :return: the VecEnv
    """
    if vec_env_cls is SubprocVecEnv:
        env_fn = _IgnoreSigintInWorker(env_fn)
    if spec.env_kind == "agents":
        monitor_path = None if monitor_dir is None else os.path.join(monitor_dir, "0")
        return make_agents_vec_env(
            env_fn,
            n_copies=n_envs,
            seed=seed,
            agent_id=spec.agent_id,
            global_state=spec.global_state,
            monitor_path=monitor_path,
        )
    return make_stacked_vec_env(
        env_fn, n_envs=n_envs, seed=seed, vec_env_cls=vec_env_cls or DummyVecEnv, monitor_dir=monitor_dir
    )


def check_env(spec: AlgoSpec, env_fn: Callable[[], ParallelEnv]) -> None:
    """
    Build one env as training would and close it, so that a bad env kwarg or an unsupported space fails
    before anything is written (the run folder is made only after this).

    :param spec: the algorithm's registry entry
    :param env_fn: builds one PettingZoo parallel env
    """
    make_vec_env_for(spec, env_fn).close()


class _IgnoreSigintInWorker:
    """
    An env factory that makes the ``SubprocVecEnv`` worker calling it ignore SIGINT: a terminal's Ctrl-C
    reaches the whole process group, and a worker that dies of it breaks the pipe the parent still needs
    to shut the envs down (``ConnectionResetError``, model not saved). The parent handles the interrupt.

    :param env_fn: builds one env
    """

    def __init__(self, env_fn: Callable[[], Any]):
        self.env_fn = env_fn

    def __call__(self) -> Any:
        if multiprocessing.parent_process() is not None:  # never in the main process (DummyVecEnv)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        return self.env_fn()


def close_vec_env(env: VecEnv | None, timeout: float = 30.0) -> None:
    """
    Close a VecEnv, also one that an interrupt left inside ``SubprocVecEnv.step_wait``: there some replies
    may already have been read, and ``close()`` would wait forever for them; read only those pending.

    :param env: the VecEnv (``None``: nothing to do)
    :param timeout: seconds to wait for the pending replies, all workers together
    """
    if env is None:
        return
    base = env.unwrapped
    if isinstance(base, SubprocVecEnv) and base.waiting and not base.closed:
        deadline = time.monotonic() + timeout
        for remote in base.remotes:
            if remote.poll(max(deadline - time.monotonic(), 0.0)):
                remote.recv()
        base.waiting = False
    env.close()


def agents_per_step(spec: AlgoSpec, env: VecEnv) -> int:
    """How many SB3 timesteps one environment step is: ``n_agents`` for agents-as-envs, else 1."""
    if spec.env_kind == "agents":
        return env.unwrapped.n_agents  # type: ignore[attr-defined]
    return 1
