"""
Train any zoo algorithm on a PettingZoo parallel env, rl-baselines3-zoo style.

Quick start (a few minutes on 2 cores)::

    python zoo/train.py --algo pemaddpg --env urban_inspection_v0 -n 5000

Hyperparameters come from ``hyperparams/<algo>.yml`` (the env id's entry, else ``default``), then
``-params key:value`` overrides; ``--env-kwargs`` is merged key by key over the YAML's ``env_kwargs``.
``-n`` counts environment steps for every algorithm (the agents-as-envs algorithms ``ddpg`` and ``mappo``
make ``n_agents`` SB3 timesteps of each). The run folder layout is described in ``zoo/zoo_utils.py``.

From Python: :func:`resolve_hyperparams` -> :func:`create_model` builds a model from resolved
hyperparameters, :func:`train` runs a whole training from parsed arguments (see :func:`parse_args`).
"""

from __future__ import annotations

import argparse
import copy
import csv
import inspect
import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import yaml
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.utils import StoreDict as _ZooStoreDict
from rl_zoo3.utils import get_class_by_name
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, ProgressBarCallback
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv
from torch import nn

import zoo_utils
from zoo_utils import (
    MAX_TRAIN_SEED,
    VALIDATION_SEED,
    AlgoSpec,
    EpisodeLogCallback,
    MetricsEvalCallback,
    agents_per_step,
    env_name,
    get_algo,
    get_env_factory,
    make_env_fn,
    make_vec_env_for,
)

REPO_ROOT = Path(__file__).resolve().parent.parent
HYPERPARAMS_DIR = REPO_ROOT / "hyperparams"

#: Keys of a hyperparameter entry that the zoo consumes (the others go to the algorithm's constructor).
ZOO_KEYS = ("n_timesteps", "n_envs", "env_kwargs", "noise_type", "noise_std")
#: Constructor parameters set by command-line flags, never by the hyperparameters.
FLAG_PARAMETERS = {"env": "--env", "seed": "--seed", "verbose": "--verbose", "device": "--device",
                   "tensorboard_log": "-tb"}  # fmt: skip
#: Hyperparameters that may be schedules (``lin_<initial value>``), converted with rl-zoo's parser.
SCHEDULE_KEYS = ("learning_rate", "critic_learning_rate", "clip_range", "clip_range_vf")
#: Hyperparameters given as Python expressions in a string (rl-zoo format).
EVAL_KEYS = ("policy_kwargs", "replay_buffer_kwargs", "env_kwargs")
VERSIONED_PACKAGES = ("sb3-pemaddpg", "stable_baselines3", "rl_zoo3", "torch", "numpy", "gymnasium", "pettingzoo",
                      "supersuit")  # fmt: skip


class StoreDict(_ZooStoreDict):
    """rl-zoo's ``key:value`` argparse action, with an error naming the value it cannot parse."""

    def __call__(self, parser, namespace, values, option_string=None):
        for value in values:
            if ":" not in value:
                parser.error(f"{option_string}: {value!r} is not key:value")
        try:
            super().__call__(parser, namespace, values, option_string)
        except Exception as error:
            parser.error(f"{option_string}: cannot parse {values} (values are Python expressions): {error!r}")


# --------------------------------------------------------------------------------- hyperparameters
def constructor_parameters(cls: type) -> set[str]:
    """The keyword parameters of ``cls``'s constructor, following ``**kwargs`` up the class hierarchy."""
    names: set[str] = set()
    for klass in cls.__mro__:
        if "__init__" not in vars(klass):
            continue
        params = inspect.signature(vars(klass)["__init__"]).parameters.values()
        names.update(p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))
        if not any(p.kind == p.VAR_KEYWORD for p in params):
            break
    return names - {"self", "_init_setup_model"}


def read_hyperparams(algo: str, env_id: str, conf_file: str | None = None) -> tuple[dict[str, Any], str]:
    """
    :param algo: the algorithm
    :param env_id: the env id (its entry is used, else ``default``)
    :param conf_file: the YAML file (default ``hyperparams/<algo>.yml``)
    :return: a copy of the entry, and where it came from (for messages)
    """
    path = Path(conf_file) if conf_file else HYPERPARAMS_DIR / f"{algo}.yml"
    if not path.is_file():
        raise FileNotFoundError(f"Hyperparameter file {path} not found.")
    with open(path) as file:
        entries = yaml.safe_load(file) or {}
    if not isinstance(entries, dict):
        raise ValueError(f"{path} must map env ids to hyperparameters, got {type(entries).__name__}.")
    key = env_id if env_id in entries else "default"
    if key not in entries:
        raise ValueError(f"No hyperparameters for {env_id!r} nor 'default' in {path}.")
    return dict(entries[key] or {}), f"{path} [{key}]"


def check_hyperparams(algo: str, hyperparams: dict[str, Any], source: str = "the hyperparameters") -> None:
    """
    Refuse keys that are neither constructor parameters of the algorithm nor zoo keys, keys set by flags,
    and values that contradict the variant's fixed settings.
    """
    spec = get_algo(algo)
    known = constructor_parameters(spec.cls) - set(FLAG_PARAMETERS)
    for key, value in hyperparams.items():
        if key in FLAG_PARAMETERS:
            raise ValueError(f"Hyperparameter {key!r} in {source} is set with {FLAG_PARAMETERS[key]}, not in the YAML.")
        if key not in known and key not in ZOO_KEYS:
            import difflib

            close = difflib.get_close_matches(key, sorted(known | set(ZOO_KEYS)), n=3)
            hint = f" Did you mean {close}?" if close else ""
            raise ValueError(
                f"Unknown hyperparameter {key!r} in {source}: not a parameter of {spec.cls.__name__} nor a zoo key "
                f"{list(ZOO_KEYS)}.{hint}"
            )
        if key in spec.fixed_kwargs and value != spec.fixed_kwargs[key]:
            raise ValueError(
                f"Algo {algo!r} fixes {key}={spec.fixed_kwargs[key]!r}; {source} sets {key}={value!r}. Remove it."
            )


def parse_kwargs(key: str, value: Any) -> dict[str, Any]:
    """A ``dict(...)`` string of the YAML (rl-zoo format) as a dict; ``nn`` and ``th`` are in scope."""
    if isinstance(value, str):
        try:
            value = eval(value, {"nn": nn, "th": th, "np": np})
        except Exception as error:
            raise ValueError(f"Malformed {key} {value!r}: {type(error).__name__}: {error}") from error
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ValueError(f"Malformed {key}: expected a dict (e.g. 'dict(net_arch=[256, 256])'), got {value!r}.")
    return value


def resolve_hyperparams(
    algo: str,
    env_id: str,
    conf_file: str | None = None,
    overrides: dict[str, Any] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    base: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], str]:
    """
    The run's hyperparameters in YAML form (strings kept, as saved in ``config.yml``), checked.

    :param algo: the algorithm
    :param env_id: the env id
    :param conf_file: the YAML file (default ``hyperparams/<algo>.yml``)
    :param overrides: ``-params`` values, over the YAML's
    :param env_kwargs: ``--env-kwargs``, merged key by key over the YAML's ``env_kwargs``
    :param base: hyperparameters to start from instead of the YAML (a resumed run's ``config.yml``)
    :return: the hyperparameters (``env_kwargs`` always a dict) and where they came from
    """
    get_algo(algo)
    if base is not None:
        hyperparams, source = dict(base), "the trained agent's config.yml"
    else:
        hyperparams, source = read_hyperparams(algo, env_id, conf_file)
    if overrides:
        hyperparams.update(overrides)
        source += " or -params"
    check_hyperparams(algo, hyperparams, source)
    hyperparams["env_kwargs"] = {**parse_kwargs("env_kwargs", hyperparams.get("env_kwargs")), **(env_kwargs or {})}
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        if key in hyperparams:
            parse_kwargs(key, hyperparams[key])  # fail now, not after the env is built
    return hyperparams, source


def _action_noise(noise_type: str, noise_std: float, env: VecEnv) -> ActionNoise:
    # The noise has the action space's whole shape ((n_agents, act_dim) for stacked envs), unlike rl-zoo's
    # `noise_type` handling, which assumes a flat action space.
    shape = env.action_space.shape
    noise_classes = {"normal": NormalActionNoise, "ornstein-uhlenbeck": OrnsteinUhlenbeckActionNoise}
    if noise_type.strip() not in noise_classes:
        raise ValueError(f"Unknown noise_type {noise_type!r}; choose one of {sorted(noise_classes)}.")
    return noise_classes[noise_type.strip()](mean=np.zeros(shape), sigma=float(noise_std) * np.ones(shape))


def model_kwargs(algo: str, hyperparams: dict[str, Any], env: VecEnv) -> dict[str, Any]:
    """
    Constructor keyword arguments from resolved hyperparameters: schedules, ``dict(...)`` strings, action
    noise and the variant's fixed settings; the zoo keys are dropped.
    """
    spec = get_algo(algo)
    kwargs = {key: value for key, value in hyperparams.items() if key not in ZOO_KEYS}
    for key in SCHEDULE_KEYS:
        if kwargs.get(key) is not None:
            try:
                kwargs[key] = ExperimentManager._preprocess_schedules({"learning_rate": kwargs[key]})["learning_rate"]
            except ValueError as error:
                raise ValueError(f"Invalid {key} {kwargs[key]!r}: use a number or 'lin_<initial value>'.") from error
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        if key in kwargs:
            # A copy: SB3 algorithms add entries to their policy_kwargs, which must not reach config.yml.
            kwargs[key] = copy.deepcopy(parse_kwargs(key, kwargs[key]))
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    if isinstance(kwargs.get("policy"), str) and "." in kwargs["policy"]:
        kwargs["policy"] = get_class_by_name(kwargs["policy"])
    noise = (hyperparams["noise_type"], hyperparams.get("noise_std", 0.1)) if "noise_type" in hyperparams else None
    noise = noise or spec.default_noise
    if noise is not None and noise[0]:
        kwargs["action_noise"] = _action_noise(noise[0], noise[1], env)
    kwargs.update(spec.fixed_kwargs)
    return kwargs


def create_model(
    algo: str,
    env: VecEnv,
    hyperparams: dict[str, Any],
    seed: int | None = None,
    device: str = "auto",
    tensorboard_log: str | None = None,
    verbose: int = 1,
) -> BaseAlgorithm:
    """
    Build a model from resolved hyperparameters (see :func:`resolve_hyperparams`).

    :param algo: the algorithm
    :param env: the VecEnv (from :func:`zoo_utils.make_vec_env_for`)
    :param hyperparams: the resolved hyperparameters, YAML form
    :param seed: the model's seed
    :param device: the torch device
    :param tensorboard_log: the TensorBoard folder (``None``: none)
    :param verbose: verbosity
    :return: the model
    """
    spec = get_algo(algo)
    kwargs = model_kwargs(algo, hyperparams, env)
    try:
        return spec.cls(env=env, seed=seed, device=device, tensorboard_log=tensorboard_log, verbose=verbose, **kwargs)
    except TypeError as error:
        name = spec.cls.__name__
        raise ValueError(f"Cannot build {name} from the hyperparameters (check policy_kwargs): {error}") from None


# ------------------------------------------------------------------------------------------ run files
def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def git_commit() -> dict[str, Any]:
    """The repository's commit and whether the working tree had changes (``None`` outside git)."""
    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip() if out.returncode == 0 else None

    status = git("status", "--porcelain", "--untracked-files=no")
    return {"git_commit": git("rev-parse", "HEAD"), "git_dirty": None if status is None else bool(status)}


def _yaml_safe(value: Any) -> Any:
    """Values as YAML can write them: containers recursively, other objects as their repr."""
    if isinstance(value, dict):
        return {str(key): _yaml_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_yaml_safe(item) for item in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, np.generic):
        return value.item()
    return repr(value)


def _copy_previous_episodes(previous_dir: Path, run_dir: Path, up_to_timesteps: int) -> tuple[int, float]:
    """Start a resumed run's ``episodes.csv`` with the trained agent's rows up to its step counter."""
    path = previous_dir / "episodes.csv"
    if not path.is_file():
        return 0, 0.0
    with open(path, newline="") as file:
        rows = [row for row in csv.DictReader(file) if int(row["timesteps"]) <= up_to_timesteps]
    with open(run_dir / "episodes.csv", "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(zoo_utils.EPISODE_COLUMNS))
        writer.writeheader()
        writer.writerows(rows)
    return len(rows), float(rows[-1]["wall_time_s"]) if rows else 0.0


# -------------------------------------------------------------------------------------------- training
@dataclass
class TrainResult:
    """
    :param run_dir: the run folder
    :param model: the trained model (its envs closed)
    :param completed: training ran to its end (``training_complete.json`` written)
    :param metrics: the last evaluation's aggregate (``None`` when interrupted)
    """

    run_dir: Path
    model: BaseAlgorithm
    completed: bool
    metrics: dict[str, float] | None


def _seed(args: argparse.Namespace, n_envs: int) -> int:
    if args.seed < 0:
        return int(np.random.randint(0, MAX_TRAIN_SEED - n_envs))
    if args.seed + n_envs > MAX_TRAIN_SEED:
        raise ValueError(
            f"--seed {args.seed}: training seeds (seed + env copy) must stay below {MAX_TRAIN_SEED}, apart from the "
            f"validation ({VALIDATION_SEED}...) and evaluation ({zoo_utils.EVAL_SEEDS[0]}...) seeds."
        )
    return args.seed


def train(args: argparse.Namespace) -> TrainResult:
    """
    Run one training and write its run folder.

    :param args: the parsed command line (:func:`parse_args`)
    :return: the run folder, model, whether it completed, and the last evaluation's metrics
    """
    spec: AlgoSpec = get_algo(args.algo)
    get_env_factory(args.env)  # an unknown env id fails before anything is written
    if args.num_threads > 0:
        th.set_num_threads(args.num_threads)

    base, previous_dir = None, None
    if args.trained_agent:
        if not (args.trained_agent.endswith(".zip") and os.path.isfile(args.trained_agent)):
            raise FileNotFoundError(f"--trained-agent {args.trained_agent!r} must be an existing .zip model file.")
        previous_dir = Path(args.trained_agent).parent
        if (previous_dir / "config.yml").is_file():
            # The trained agent's own settings (env kwargs included), so that it resumes on the same task.
            base = yaml.safe_load((previous_dir / "config.yml").read_text()).get("hyperparams")
    hyperparams, source = resolve_hyperparams(
        args.algo, args.env, args.conf_file, args.hyperparams, args.env_kwargs, base=base
    )
    if args.trial_id is not None:
        import optimize

        hyperparams = optimize.load_trial_hyperparams(args, hyperparams)
        source += f" with trial {args.trial_id} of study {args.study_name!r}"
    if args.n_envs is not None:
        hyperparams["n_envs"] = args.n_envs
    n_envs = int(hyperparams.get("n_envs", 1))
    n_timesteps = args.n_timesteps if args.n_timesteps > 0 else int(hyperparams.get("n_timesteps", 0))
    if n_timesteps <= 0:
        raise ValueError(f"No n_timesteps in {source}; pass -n.")
    seed = _seed(args, n_envs)
    env_kwargs = hyperparams["env_kwargs"]
    if args.verbose > 0:
        print(f"Hyperparameters from {source}:\n{yaml.safe_dump(_yaml_safe(hyperparams), sort_keys=True)}")

    run_dir = zoo_utils.new_run_dir(args.log_folder, args.algo, args.env)
    env_fn = make_env_fn(args.env, env_kwargs)
    vec_env_cls = {"dummy": DummyVecEnv, "subproc": SubprocVecEnv}[args.vec_env]
    env = make_vec_env_for(spec, env_fn, n_envs, seed=seed, vec_env_cls=vec_env_cls, monitor_dir=str(run_dir))
    per_step = agents_per_step(spec, env)
    if args.tensorboard_log is None:
        tensorboard_log = None
    else:
        tensorboard_log = str(run_dir) if args.tensorboard_log == "" else os.path.join(args.tensorboard_log,
                                                                                          env_name(args.env))

    first_episode, wall_offset = 0, 0.0
    if args.trained_agent:
        if args.verbose > 0:
            print(f"Loading the trained agent {args.trained_agent}")
        model = spec.cls.load(args.trained_agent, env=env, seed=seed, device=args.device,
                              tensorboard_log=tensorboard_log, verbose=args.verbose)  # fmt: skip
        buffer_path = previous_dir / "replay_buffer.pkl"
        if buffer_path.is_file() and hasattr(model, "load_replay_buffer"):
            if args.verbose > 0:
                print(f"Loading the replay buffer {buffer_path}")
            model.load_replay_buffer(buffer_path)
        first_episode, wall_offset = _copy_previous_episodes(previous_dir, run_dir, model.num_timesteps // per_step)
    else:
        model = create_model(args.algo, env, hyperparams, seed, args.device, tensorboard_log, args.verbose)

    config = {
        "algo": args.algo,
        "env": args.env,
        "exp_id": int(run_dir.name.rsplit("_", 1)[1]),
        "seed": seed,
        "n_timesteps": n_timesteps,
        "hyperparams": hyperparams,
        "hyperparams_source": source,
        "env_kwargs": env_kwargs,
        "fixed_kwargs": spec.fixed_kwargs,
        "env_kind": spec.env_kind,
        "eval": {"eval_freq": args.eval_freq, "eval_episodes": args.eval_episodes, "n_eval_envs": args.n_eval_envs,
                 "validation_seed": VALIDATION_SEED},
        "trained_agent": args.trained_agent or None,
        "initial_num_timesteps": model.num_timesteps // per_step,
        "versions": package_versions(),
        **git_commit(),
        "command": " ".join(getattr(sys, "orig_argv", sys.argv)),
    }
    (run_dir / "config.yml").write_text(yaml.safe_dump(_yaml_safe(config), sort_keys=False))
    if args.verbose > 0:
        print(f"Log path: {run_dir}")

    callbacks: list[BaseCallback] = [EpisodeLogCallback(run_dir / "episodes.csv", per_step, first_episode, wall_offset)]
    eval_callback = None
    if args.eval_freq > 0:
        eval_env = make_vec_env_for(spec, env_fn, args.n_eval_envs, seed=VALIDATION_SEED)
        eval_callback = MetricsEvalCallback(
            eval_env, seed=VALIDATION_SEED, agents_per_step=per_step, n_eval_episodes=args.eval_episodes,
            eval_freq=max(args.eval_freq // n_envs, 1), best_model_save_path=str(run_dir), log_path=str(run_dir),
            deterministic=True, verbose=args.verbose,
        )  # fmt: skip
        callbacks.append(eval_callback)
    if args.save_freq > 0:
        callbacks.append(CheckpointCallback(max(args.save_freq // n_envs, 1), str(run_dir), name_prefix="rl_model",
                                            save_replay_buffer=args.save_replay_buffer, verbose=1))  # fmt: skip
    if args.progress:
        callbacks.append(ProgressBarCallback())

    learn_kwargs: dict[str, Any] = {}
    if args.log_interval > -1:
        learn_kwargs["log_interval"] = args.log_interval
    start_timesteps = model.num_timesteps
    completed = False
    start = time.perf_counter()
    try:
        model.learn(n_timesteps * per_step, callback=callbacks, reset_num_timesteps=not args.trained_agent,
                    tb_log_name=args.algo, **learn_kwargs)  # fmt: skip
        completed = True
    except KeyboardInterrupt:
        print("Interrupted: saving the model; training_complete.json is not written.")
    finally:
        wall_time = time.perf_counter() - start
        for callback in callbacks:
            if not isinstance(callback, CheckpointCallback):
                callback.on_training_end()  # flush and close the CSV files, also after Ctrl-C
        for vec_env in (env, eval_callback.eval_env if eval_callback else None):
            try:
                if vec_env is not None:
                    vec_env.close()
            except EOFError:
                pass

    # An explicit suffix: SB3 adds none to names with a dot (module:factory env ids).
    model.save(run_dir / f"{env_name(args.env)}.zip")
    if args.save_replay_buffer and hasattr(model, "save_replay_buffer"):
        model.save_replay_buffer(run_dir / "replay_buffer.pkl")
    if args.verbose > 0:
        print(f"Saved the model to {run_dir / env_name(args.env)}.zip")
    if not completed:
        return TrainResult(run_dir, model, False, None)

    metrics = eval_callback.last_aggregate if eval_callback is not None else None
    if metrics is None:
        # No evaluation during training: a final one on the validation seeds, written like the others.
        seeds = [VALIDATION_SEED + i for i in range(args.eval_episodes)]
        records = zoo_utils.play_episodes(model, env_fn, seeds, spec=spec)
        metrics = {"timesteps": model.num_timesteps // per_step, **zoo_utils.aggregate(records)}
        writer = zoo_utils._CsvWriter(run_dir / "eval_metrics.csv", zoo_utils.EVAL_METRICS_COLUMNS)
        writer.write(metrics)
        writer.close()
    steps = (model.num_timesteps - start_timesteps) // per_step
    summary = {
        "num_timesteps": model.num_timesteps // per_step,
        "wall_time_s": round(wall_time, 3),
        "steps_per_second": round(steps / max(wall_time, 1e-9), 3),
        "algo": args.algo,
        "env": args.env,
        "seed": seed,
    }
    (run_dir / "training_complete.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"Trained {steps} env steps in {wall_time:.1f} s ({summary['steps_per_second']:.1f} steps/s).")
    print(f"Evaluation at {int(metrics['timesteps'])} steps: {zoo_utils.format_metrics(metrics)}")
    return TrainResult(run_dir, model, True, metrics)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line, rl-zoo's flag names and meanings."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", type=str, default="pemaddpg", help=f"one of {sorted(zoo_utils.ALGOS)}")
    parser.add_argument("--env", type=str, default="urban_inspection_v0",
                        help=f"one of {sorted(zoo_utils.ENVS)} or module:factory of a PettingZoo parallel env")
    parser.add_argument("-tb", "--tensorboard-log", nargs="?", const="", default=None,
                        help="TensorBoard events: in the run folder (no value) or under FOLDER/<env>/")
    parser.add_argument("-i", "--trained-agent", type=str, default="",
                        help="resume from this model .zip (step counter continues; its replay buffer is loaded)")
    parser.add_argument("-n", "--n-timesteps", type=int, default=-1,
                        help="environment steps (further steps with -i); default: the YAML's n_timesteps")
    parser.add_argument("--num-threads", type=int, default=-1, help="torch threads (-1: torch's default)")
    parser.add_argument("--log-interval", type=int, default=-1, help="log every N episodes/rollouts (-1: default)")
    parser.add_argument("--eval-freq", type=int, default=25_000,
                        help="evaluate every N environment steps (<= 0: only a final evaluation)")
    parser.add_argument("--eval-episodes", type=int, default=10, help="episodes per evaluation")
    parser.add_argument("--n-eval-envs", type=int, default=1, help="env copies of the evaluations")
    parser.add_argument("--save-freq", type=int, default=-1, help="checkpoint every N environment steps")
    parser.add_argument("--save-replay-buffer", action="store_true", help="save the replay buffer too")
    parser.add_argument("-f", "--log-folder", type=str, default="logs", help="the log folder")
    parser.add_argument("--seed", type=int, default=-1, help=f"random seed (-1: random; below {MAX_TRAIN_SEED})")
    parser.add_argument("--vec-env", type=str, default="dummy", choices=["dummy", "subproc"], help="VecEnv type")
    parser.add_argument("--n-envs", type=int, default=None, help="env copies (default: the YAML's n_envs, else 1)")
    parser.add_argument("--device", type=str, default="auto", help="torch device: auto, cpu, cuda")
    parser.add_argument("-params", "--hyperparams", type=str, nargs="+", action=StoreDict,
                        help="override hyperparameters, e.g. learning_rate:0.001 policy_kwargs:'dict(net_arch=[64])'")
    parser.add_argument("--env-kwargs", type=str, nargs="+", action=StoreDict,
                        help="env keyword arguments, e.g. max_steps:100 n_followers:4")
    parser.add_argument("-conf", "--conf-file", type=str, default=None,
                        help="hyperparameter YAML (default: hyperparams/<algo>.yml)")
    parser.add_argument("-P", "--progress", action="store_true", help="show a progress bar (tqdm, rich)")
    parser.add_argument("--verbose", type=int, default=1, help="0: quiet, 1: info, 2: debug")
    import optimize  # here, not at the top: optimize imports this module

    optimize.add_optuna_arguments(parser)
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> TrainResult | Any:
    """One training, or with ``-optimize`` a hyperparameter search (then the ``optuna.Study``)."""
    args = parse_args(argv)
    if args.optimize_hyperparameters:
        import optimize

        return optimize.hyperparameters_optimization(args)
    return train(args)


if __name__ == "__main__":
    main()
