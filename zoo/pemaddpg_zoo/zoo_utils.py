"""
The glue the zoo's scripts share: the algorithm and env registries, the seed ranges, the run folder
layout, playing seeded episodes with any trained agent, and the callbacks that write the per-episode and
per-evaluation metrics of a training run.

Run folder (``zoo/train.py`` writes it, ``zoo/evaluate.py`` and ``zoo/compare.py`` read it)::

    <log-folder>/<algo>/<env_name>_<exp_id>/
        <env_name>.zip            final model (also written on Ctrl-C)
        best_model.zip            best model of the evaluations during training (when --eval-freq > 0)
        replay_buffer.pkl         with --save-replay-buffer (off-policy algorithms)
        config.yml                resolved hyperparameters, env kwargs, seeds, package versions, git commit
        *.monitor.csv             SB3 Monitor (stacked algorithms: one team row per episode and env copy;
                                  agents-as-envs algorithms: VecMonitor, one row per agent and episode)
        evaluations.npz           SB3 EvalCallback's (timesteps, results, ep_lengths)
        eval_metrics.csv          EVAL_METRICS_COLUMNS, one row per evaluation: the learning curve (MCR
                                  against environment steps, one deterministic episode per validation seed)
        episodes.csv              EPISODE_COLUMNS, one row per finished training episode of the team
        checkpoints/              checkpoint_<steps>/ folders (--checkpoint-freq; the last two), for --resume
        *.before_<steps>.monitor.csv  the Monitor files of a run resumed at <steps> (SB3's load_results reads all)
        training_complete.json    only when training finished normally (not on Ctrl-C)
        <algo>_1/                 TensorBoard events with ``-tb`` and no folder

``env_name`` is the env id with ``:`` and ``/`` replaced by ``-`` (``module:factory`` ids). All step
counts in these files (``timesteps``, ``num_timesteps``) are environment steps (joint steps of the
team), for every algorithm: SB3's own counter of the agents-as-envs algorithms (``ddpg``, ``mappo``)
counts agent transitions, ``n_agents`` per environment step, and is divided by ``n_agents`` here.
"""

from __future__ import annotations

import argparse
import csv
import functools
import importlib
import multiprocessing
import os
import re
import signal
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pettingzoo.utils.env import ParallelEnv
from rl_zoo3.utils import get_latest_run_id
from stable_baselines3 import DDPG
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from pemaddpg_zoo.report import END_COUNT_KEYS, SUCCESS_ONLY, end_counts
from sb3_pemaddpg import MADDPG, PEMADDPG, ParallelEnvToGymEnv, make_stacked_vec_env
from sb3_pemaddpg.common.agents_as_envs import AgentsVecEnv, make_agents_vec_env
from sb3_pemaddpg.mappo import MAPPO
from urban_uav.metrics import END_CAUSES, END_DETAILS

# ---------------------------------------------------------------------------------------------- seeds
#: Final evaluations (``zoo/evaluate.py``) play one episode per seed of this list, the same for every
#: algorithm. Each episode resets a fresh env with its seed, so it is the first draw of that seed's stream.
EVAL_SEEDS: list[int] = list(range(1_000_000, 1_000_100))
#: The evaluations during training (EvalCallback, best-model selection) reseed their env copies with
#: ``VALIDATION_SEED + i`` before each evaluation, so that every evaluation plays the same episodes and
#: model selection never sees the final evaluation's episodes.
VALIDATION_SEED = 500_000
#: Training env copy ``i`` gets ``seed + i`` (its episodes continue that seed's stream), and the training
#: seed must stay below this bound, so training, validation and final evaluation never share a seed.
MAX_TRAIN_SEED = 100_000


def validation_seeds(n_episodes: int) -> list[int]:
    """
    The seeds of an evaluation during training with ``n_episodes`` episodes: ``VALIDATION_SEED + i``, one
    env copy and one episode each (the learning curve), disjoint from the training seeds and
    :data:`EVAL_SEEDS`.

    :param n_episodes: episodes per evaluation
    :return: the seeds
    """
    if not 1 <= n_episodes <= EVAL_SEEDS[0] - VALIDATION_SEED:
        raise ValueError(f"Evaluation episodes must be in [1, {EVAL_SEEDS[0] - VALIDATION_SEED}], got {n_episodes}.")
    return list(range(VALIDATION_SEED, VALIDATION_SEED + n_episodes))

# ------------------------------------------------------------------------------------------- metrics
METRIC_KEYS = ("MCR", "OAR", "FKR", "FT", "FD", "EP")
#: Columns of ``episodes.csv``: per-episode metrics as the env reports them (MCR and OAR 0/1, FKR a fraction).
EPISODE_COLUMNS = ("episode", "timesteps", "team_reward", "is_success", *METRIC_KEYS, "end_cause", "end_detail",
                   "wall_time_s")  # fmt: skip
#: Columns of ``eval_metrics.csv``: :func:`summarize_episodes` of the evaluation's episodes (MCR, OAR, BVR,
#: FKR in %; FT, FD, EP means over the successful episodes, NaN when none succeeded; end counts).
EVAL_METRICS_COLUMNS = ("timesteps", "mean_reward", "std_reward", *METRIC_KEYS, "BVR", "n_episodes", "n_success",
                        *END_COUNT_KEYS)  # fmt: skip


# ------------------------------------------------------------------------------------------ registries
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
}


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
            "parallel env (e.g. 'mpe2.simple_spread_v3:parallel_env')."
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
            env_fn, n_copies=n_envs, seed=seed, agent_id=spec.agent_id, global_state=spec.global_state,
            monitor_path=monitor_path,
        )  # fmt: skip
    return make_stacked_vec_env(env_fn, n_envs=n_envs, seed=seed, vec_env_cls=vec_env_cls or DummyVecEnv,
                                monitor_dir=monitor_dir)  # fmt: skip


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


# ---------------------------------------------------------------------------------- command line
def add_num_threads_argument(parser: argparse.ArgumentParser) -> None:
    """``--num-threads``, default 1: see :func:`set_num_threads`."""
    parser.add_argument("--num-threads", type=int, default=1,
                        help="torch threads of this process (default 1: the zoo's small networks run fastest on "
                             "one, and several slow down many times over when another process holds a core; "
                             "0 or -1: torch's default)")  # fmt: skip


def set_num_threads(num_threads: int) -> None:
    """
    :param num_threads: torch threads (``<= 0``: leave torch's default, one per core)
    """
    if num_threads > 0:
        import torch as th

        th.set_num_threads(num_threads)


#: ``scheme://user:password@`` in a URL; the password runs to the last ``@`` before a space, so that one
#: with an unencoded ``@`` is hidden whole.
_URL_PASSWORD = re.compile(r"(?P<head>[A-Za-z][A-Za-z0-9+.\-]*://[^:/@\s]*):\S*@")


def redact_credentials(text: str) -> str:
    """
    ``text`` with the password of every URL in it replaced by ``***`` (``postgresql://u:***@host/db``),
    for anything that is recorded: reports, study attributes, ``config.yml``, logs, printed commands.
    """
    return _URL_PASSWORD.sub(r"\g<head>:***@", text)


def command_line() -> str:
    """This process's command line as it is recorded, credentials redacted."""
    return redact_credentials(" ".join(getattr(sys, "orig_argv", sys.argv)))


# -------------------------------------------------------------------------------------------- runs
def plain_data(value: Any) -> Any:
    """Values as YAML and JSON can write them (``config.yml``, the Optuna storage): containers recursively, numpy
    scalars as Python numbers, other objects (classes, schedules) as their repr."""
    if isinstance(value, dict):
        return {str(key): plain_data(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_data(item) for item in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, np.generic):
        return value.item()
    return repr(value)


def run_dir_name(env_id: str, exp_id: int) -> str:
    return f"{env_name(env_id)}_{exp_id}"


def new_run_dir(log_folder: str, algo: str, env_id: str) -> Path:
    """The next run folder ``<log_folder>/<algo>/<env_name>_<latest + 1>`` (rl-zoo numbering), created."""
    log_path = os.path.join(log_folder, algo)
    path = Path(log_path) / run_dir_name(env_id, get_latest_run_id(log_path, env_name(env_id)) + 1)
    path.mkdir(parents=True, exist_ok=False)
    return path


def find_run_dir(log_folder: str, algo: str, env_id: str, exp_id: int | None = None) -> Path:
    """
    :param log_folder: the ``-f`` folder
    :param algo: the algorithm
    :param env_id: the env id
    :param exp_id: the run number (``None`` or ``0``: the latest)
    :return: the run folder
    """
    log_path = os.path.join(log_folder, algo)
    if not exp_id:
        exp_id = get_latest_run_id(log_path, env_name(env_id))
        if exp_id == 0:
            raise FileNotFoundError(f"No run of {algo} on {env_id} under {log_path}/ (train one with zoo/train.py).")
    path = Path(log_path) / run_dir_name(env_id, exp_id)
    if not path.is_dir():
        raise FileNotFoundError(f"Run folder {path} does not exist.")
    return path


def load_model(run_dir: str | Path, algo: str, env_id: str, best: bool = False, device: str = "auto") -> BaseAlgorithm:
    """
    Load the final (or best) model of a run.

    :param run_dir: the run folder
    :param algo: the algorithm that trained it
    :param env_id: the env id
    :param best: load ``best_model.zip`` instead of ``<env_name>.zip``
    :param device: the torch device
    :return: the model (no env attached)
    """
    path = Path(run_dir) / ("best_model.zip" if best else f"{env_name(env_id)}.zip")
    if not path.is_file():
        hint = " (the run did not evaluate during training: drop --load-best)" if best else ""
        raise FileNotFoundError(f"No model at {path}{hint}.")
    return load_model_file(path, algo, device)


#: The entry of a policy-only zip (``zoo/export_policy.py``) that records where it came from.
POLICY_ONLY_ENTRY = "zoo_policy_only.json"


def load_model_file(path: str | Path, algo: str, device: str = "auto") -> BaseAlgorithm:
    """
    Load a model ``.zip``: a full SB3 save, or a policy-only zip of ``zoo/export_policy.py`` (SB3's ``load``
    insists on the optimizers' state, which such a zip leaves out: its networks are loaded as SB3 would,
    without the optimizers; it can predict, not train on).

    :param path: the ``.zip`` (a pickle: load only files you trust)
    :param algo: the algorithm that trained it
    :param device: the torch device
    :return: the model (no env attached)
    """
    import zipfile

    from stable_baselines3.common.save_util import load_from_zip_file

    cls = get_algo(algo).cls
    with zipfile.ZipFile(path) as archive:
        policy_only = POLICY_ONLY_ENTRY in archive.namelist()
    if not policy_only:
        return cls.load(path, device=device)
    data, params, pytorch_variables = load_from_zip_file(path, device=device)
    # SB3's load, up to set_parameters, which here loads only the networks the zip has.
    model = cls(policy=data["policy_class"], env=None, device=device, _init_setup_model=False)
    model.__dict__.update(data)
    model._setup_model()
    model.set_parameters(params, exact_match=False, device=device)
    for name, value in (pytorch_variables or {}).items():
        if value is not None:
            from stable_baselines3.common.utils import recursive_setattr

            recursive_setattr(model, f"{name}.data", value.data)
    return model


def read_policy_only_info(path: str | Path) -> dict[str, Any] | None:
    """What ``zoo/export_policy.py`` recorded in a policy-only zip (algo, env, env_kwargs, source), else ``None``."""
    import json
    import zipfile

    with zipfile.ZipFile(path) as archive:
        if POLICY_ONLY_ENTRY not in archive.namelist():
            return None
        return json.loads(archive.read(POLICY_ONLY_ENTRY))


# ------------------------------------------------------------------------------------------ episodes
def _episode_record(seed: int, agents: Sequence[str], returns: np.ndarray, length: int, info: dict) -> dict[str, Any]:
    metrics = info.get("episode_metrics", {})
    record: dict[str, Any] = {
        "seed": seed,
        "team_reward": float(np.mean(returns)),
        "is_success": bool(info.get("is_success", False)),
        "length": length,
    }
    for key in METRIC_KEYS:
        record[key] = float(metrics[key]) if key in metrics else float("nan")
    record["end_cause"] = str(metrics.get("end_cause", ""))
    record["end_detail"] = str(metrics.get("end_detail", ""))
    record.update({f"return_{agent}": float(value) for agent, value in zip(agents, returns)})
    return record


def play_episodes(
    agent: Any,
    env_fn: Callable[[], ParallelEnv],
    seeds: Sequence[int],
    spec: AlgoSpec | None = None,
    deterministic: bool = True,
    on_episode_end: Callable[[int, dict[str, Any], Any], None] | None = None,
) -> list[dict[str, Any]]:
    """
    Play one episode per seed on a fresh env, each reset with its seed.

    :param agent: anything with SB3's ``predict``: a stacked model (PE-MADDPG, MADDPG), an agents-as-envs
        model (DDPG, MAPPO: give its ``spec``) or ``urban_uav.ScriptedPlanner``
    :param env_fn: builds the PettingZoo parallel env
    :param seeds: the episode seeds (e.g. :data:`EVAL_SEEDS`)
    :param spec: the algorithm's registry entry (``None``: stacked observations, as the scripted planner reads)
    :param deterministic: deterministic actions
    :param on_episode_end: called as ``f(index, record, history)`` after each episode, ``history`` the env's
        ``EpisodeHistory`` of it (``None`` when the env keeps none), e.g. to render it
    :return: one record per episode: seed, team_reward (mean of the agents' returns), is_success, length,
        MCR, OAR, FKR, FT, FD, EP (NaN when the env reports no ``episode_metrics``), end_cause, end_detail,
        and ``return_<agent>`` for every agent
    """
    if spec is not None and spec.env_kind == "agents":
        # The agents-as-envs VecEnv itself builds each agent's observation, as in training.
        vec_env = AgentsVecEnv([env_fn], agent_id=spec.agent_id, global_state=spec.global_state)
        stacked_env = vec_env.envs[0]
    else:
        vec_env = None
        stacked_env = ParallelEnvToGymEnv(env_fn())
    agents = stacked_env.possible_agents
    records = []
    try:
        for index, seed in enumerate(seeds):
            returns = np.zeros(len(agents))
            if vec_env is not None:
                vec_env.seed(int(seed))
                obs = vec_env.reset()
            else:
                obs, _ = stacked_env.reset(seed=int(seed))
            # Held before the last step: the agents-as-envs VecEnv resets (a new history) when the episode ends.
            history = getattr(stacked_env.parallel_env.unwrapped, "history", None)
            length, done = 0, False
            while not done:
                action, _ = agent.predict(obs, deterministic=deterministic)
                if vec_env is not None:
                    obs, rewards, dones, infos = vec_env.step(action)
                    returns += rewards
                    done, info = bool(dones[0]), infos[0]
                else:
                    obs, _, terminated, truncated, info = stacked_env.step(action)
                    returns += info["agent_rewards"]
                    done = terminated or truncated
                length += 1
            record = _episode_record(int(seed), agents, returns, length, info)
            records.append(record)
            if on_episode_end is not None:
                on_episode_end(index, record, history)
    finally:
        (vec_env or stacked_env).close()
    return records


def summarize_episodes(episode_metrics: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """
    ``urban_uav.aggregate_metrics`` (MCR, OAR, BVR, FKR in %; FT, FD, EP over the successful episodes) plus
    the episode counts by end (:data:`END_COUNT_KEYS`), so that a summary shows why episodes ended.

    :param episode_metrics: the episodes' ``episode_metrics`` (or :func:`play_episodes` records)
    :return: the aggregate
    """
    from urban_uav import aggregate_metrics

    return {**aggregate_metrics(episode_metrics), **end_counts(episode_metrics)}


def aggregate(records: Sequence[dict[str, Any]]) -> dict[str, float]:
    """
    :func:`summarize_episodes` of :func:`play_episodes` records plus the team reward's mean and std; the
    metrics are NaN when the env reports none (non-urban envs).
    """
    rewards = np.array([r["team_reward"] for r in records], dtype=float)
    out = {"mean_reward": float(rewards.mean()), "std_reward": float(rewards.std())}
    with_metrics = [r for r in records if not np.isnan(r["MCR"])]
    if with_metrics:
        out.update(summarize_episodes(with_metrics))
    else:
        out.update({key: float("nan") for key in METRIC_KEYS})
        out.update(n_episodes=float(len(records)), n_success=float("nan"))
    return out


def format_end_causes(agg: Mapping[str, float]) -> str:
    """The end counts of an aggregate on one line, e.g. ``success 3, timeout 1, collision 2 (building 2, uav
    0), out_of_bounds 4 (floor 3, ceiling 0, wall 1)``; ``""`` when it has none."""
    if not all(key in agg for key in END_COUNT_KEYS):
        return ""
    parts = []
    for cause in END_CAUSES:
        text = f"{cause} {int(agg[f'end_{cause}'])}"
        details = [detail for detail in END_DETAILS[cause] if detail]
        if details:
            text += " (" + ", ".join(f"{detail} {int(agg[f'end_{detail}'])}" for detail in details) + ")"
        parts.append(text)
    return ", ".join(parts)


def format_paired(paired: Mapping[str, float], reference: str = "the planner") -> str:
    """:func:`paired_differences` as one line."""
    n = int(paired["n_common"])
    if n == 0:
        return f"paired vs {reference}: no seed where both succeeded"
    cells = [f"d{key} {paired[f'd{key}']:+.2f} (vs {paired[f'{key}_ref']:.2f})" for key in SUCCESS_ONLY]
    return f"paired vs {reference} on the {n} seeds where both succeeded (mean difference): " + ", ".join(cells)


def format_metrics(agg: dict[str, float]) -> str:
    """The paper-style table of an aggregate: MCR, OAR (BVR beside it), FKR in %, FT, FD, EP over successful
    episodes, and the end causes."""
    def cell(key: str, unit: str = "") -> str:
        std = agg.get(f"{key}_std")
        value = agg[key]
        return f"{value:.2f}{unit}" + (f" +- {std:.2f}" if std is not None and not np.isnan(std) else "")

    rows = [
        ("MCR (mission completion rate, %)", cell("MCR")),
        ("OAR (obstacle avoidance rate, %)", cell("OAR")),
        *([("BVR (boundary violation rate, %)", cell("BVR"))] if "BVR" in agg else []),
        ("FKR (formation keeping rate, %)", cell("FKR")),
        ("FT  (flight time, steps; successful episodes)", cell("FT")),
        ("FD  (flight distance, m; successful episodes)", cell("FD")),
        ("EP  (energy proxy; successful episodes)", cell("EP")),
        ("team reward (mean of the agents' returns)", cell("mean_reward")),
    ]
    ends = format_end_causes(agg)
    if ends:
        rows.append(("end causes (episodes)", ends))
    n_success = agg.get("n_success", float("nan"))
    header = f"{int(agg.get('n_episodes', 0))} episodes"
    if not np.isnan(n_success):
        header += f", {int(n_success)} successful"
    width = max(len(name) for name, _ in rows)
    return "\n".join([header] + [f"  {name:<{width}}  {value}" for name, value in rows])


def keep_rows_up_to(source: str | Path, target: str | Path, up_to_timesteps: int, columns: Sequence[str]) -> list[dict]:
    """
    Write to ``target`` the rows of the CSV file ``source`` with ``timesteps <= up_to_timesteps`` (a resumed
    run's ``episodes.csv`` and ``eval_metrics.csv`` continue from its checkpoint; ``target`` may be
    ``source``).

    :param source: the CSV file (missing: nothing written)
    :param target: the file written, with ``columns``
    :param up_to_timesteps: the last step count kept
    :param columns: the columns written
    :return: the rows kept
    """
    source = Path(source)
    if not source.is_file():
        return []
    with open(source, newline="") as file:
        rows = [row for row in csv.DictReader(file) if float(row["timesteps"]) <= up_to_timesteps]
    with open(target, "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    return rows


# ------------------------------------------------------------------------------------------ callbacks
class _CsvWriter:
    """Appends rows to a CSV file, flushed after each row so an interrupted run keeps them."""

    def __init__(self, path: str | Path, columns: Sequence[str]):
        self.path = Path(path)
        new = not self.path.exists()
        self._file = open(self.path, "a", newline="")  # kept open for the whole run
        self._writer = csv.DictWriter(self._file, fieldnames=list(columns), extrasaction="ignore")
        if new:
            self._writer.writeheader()
            self._file.flush()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class EpisodeLogCallback(BaseCallback):
    """
    Writes ``episodes.csv``: one row per finished training episode of the team (for agents-as-envs
    VecEnvs, the agents of one env copy finish together and make one row).

    :param path: the CSV file (appended to, so a resumed run may start from copied rows)
    :param agents_per_step: SB3 timesteps per env step (``n_agents`` for agents-as-envs, else 1)
    :param first_episode: number of the first episode written (continues a resumed run's count)
    :param wall_time_offset: seconds already trained before this run (a resumed run's)
    """

    def __init__(
        self, path: str | Path, agents_per_step: int = 1, first_episode: int = 0, wall_time_offset: float = 0.0
    ):
        super().__init__()
        self.path = path
        self.agents_per_step = agents_per_step
        self.n_episodes = first_episode
        self.wall_time_offset = wall_time_offset
        self._writer: _CsvWriter | None = None
        self._start = time.perf_counter()

    def _on_training_start(self) -> None:
        self._writer = _CsvWriter(self.path, EPISODE_COLUMNS)
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        assert self._writer is not None
        infos, dones = self.locals["infos"], self.locals["dones"]
        n = self.agents_per_step
        for first in range(0, len(dones), n):
            if not dones[first]:
                continue
            team = infos[first : first + n]
            metrics = team[0].get("episode_metrics", {})
            row = {
                "episode": self.n_episodes,
                "timesteps": self.num_timesteps // n,
                # Monitor's team return is already the mean over agents; VecMonitor's are per agent.
                "team_reward": float(np.mean([info["episode"]["r"] for info in team])),
                "is_success": int(bool(team[0].get("is_success", False))),
                "end_cause": metrics.get("end_cause", ""),
                "end_detail": metrics.get("end_detail", ""),
                "wall_time_s": round(self.wall_time_offset + time.perf_counter() - self._start, 3),
            }
            row.update({key: metrics.get(key, "") for key in METRIC_KEYS})
            self._writer.write(row)
            self.n_episodes += 1
        return True

    def _on_training_end(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


class MetricsEvalCallback(EvalCallback):
    """
    SB3's ``EvalCallback`` (``evaluations.npz``, ``best_model.zip``) that also writes the metrics and end
    counts of each evaluation to ``eval_metrics.csv`` and reseeds the eval env before each evaluation, so
    that all evaluations play the same episodes. With one env copy per episode (``train.py``'s default),
    each copy plays exactly one episode, so episode ``i`` is seed ``VALIDATION_SEED + i``
    (:func:`validation_seeds`), as the final evaluation plays one episode per seed.

    :param eval_env: the eval VecEnv (from :func:`make_vec_env_for`)
    :param seed: seed of the eval env's first copy at every evaluation (:data:`VALIDATION_SEED`)
    :param agents_per_step: ``n_agents`` for agents-as-envs VecEnvs (their sub-envs are agents), else 1
    :param n_eval_episodes: team episodes per evaluation
    :param kwargs: the other arguments of ``EvalCallback`` (``eval_freq`` counts env steps per env copy)
    """

    def __init__(self, eval_env: VecEnv, seed: int = VALIDATION_SEED, agents_per_step: int = 1,
                 n_eval_episodes: int = 10, **kwargs: Any):  # fmt: skip
        # Every agent sub-env counts its own episodes: n_agents of them per team episode.
        super().__init__(eval_env, n_eval_episodes=n_eval_episodes * agents_per_step, **kwargs)
        self.seed = seed
        self.agents_per_step = agents_per_step
        self.episode_metrics: list[dict[str, Any]] = []
        self.last_aggregate: dict[str, float] | None = None
        self._writer: _CsvWriter | None = None

    def _init_callback(self) -> None:
        super()._init_callback()
        if self.log_path is not None:
            self._writer = _CsvWriter(os.path.join(os.path.dirname(self.log_path), "eval_metrics.csv"),
                                      EVAL_METRICS_COLUMNS)  # fmt: skip

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        info = locals_["info"]
        if locals_["done"] and locals_["i"] % self.agents_per_step == 0 and "episode_metrics" in info:
            self.episode_metrics.append(info["episode_metrics"])

    def _on_step(self) -> bool:
        evaluating = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        if evaluating:
            self.eval_env.seed(self.seed)
            self.episode_metrics = []
        continue_training = super()._on_step()
        if evaluating:
            if self.agents_per_step > 1 and self.log_path is not None:
                # evaluations.npz in environment steps, as every other file of the run.
                self.evaluations_timesteps[-1] = self.num_timesteps // self.agents_per_step
                successes = dict(successes=self.evaluations_successes) if self.evaluations_successes else {}
                np.savez(self.log_path, timesteps=self.evaluations_timesteps, results=self.evaluations_results,
                         ep_lengths=self.evaluations_length, **successes)  # fmt: skip

            # SB3 keeps the per-episode rewards only with a log path; without one the std is unknown.
            std_reward = float(np.std(self.evaluations_results[-1])) if self.evaluations_results else float("nan")
            agg: dict[str, float] = {"timesteps": self.num_timesteps // self.agents_per_step,
                                     "mean_reward": float(self.last_mean_reward),
                                     "std_reward": std_reward}  # fmt: skip
            if self.episode_metrics:
                agg.update(summarize_episodes(self.episode_metrics))
            self.last_aggregate = agg
            if self._writer is not None:
                self._writer.write(agg)
        return continue_training

    def restore(self, up_to_timesteps: int) -> None:
        """
        Continue a resumed run's evaluations: ``evaluations.npz`` (read back, cut to the checkpoint) goes on
        growing, and ``best_model.zip`` is replaced only by a model better than the best before.

        :param up_to_timesteps: the checkpoint's environment steps (later evaluations are dropped)
        """
        if self.log_path is None or not os.path.isfile(self.log_path + ".npz"):
            return
        with np.load(self.log_path + ".npz") as saved:
            keep = saved["timesteps"] <= up_to_timesteps
            self.evaluations_timesteps = saved["timesteps"][keep].tolist()
            self.evaluations_results = saved["results"][keep].tolist()
            self.evaluations_length = saved["ep_lengths"][keep].tolist()
            if "successes" in saved:
                self.evaluations_successes = saved["successes"][keep].tolist()
        if self.evaluations_results:
            self.best_mean_reward = float(max(np.mean(results) for results in self.evaluations_results))

    def _on_training_end(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
