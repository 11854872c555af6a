"""Run folders and models: where a training run's files go and how they are found and loaded (the seed blocks
are ``seeds.py``'s, re-exported here), in rl_zoo3's layout and numbering (``get_latest_run_id``), with the zoo's
files beside rl_zoo3's.

Run folder (``zoo/train.py`` writes it, ``zoo/evaluate.py`` and ``zoo/paper/compare.py`` read it)::

    <log-folder>/<algo>/<env_name>_<exp_id>/
        <env_name>.zip            final model (also written on Ctrl-C)
        best_model.zip            best model of the evaluations during training (when --eval-freq > 0)
        replay_buffer.pkl         with --save-replay-buffer (off-policy algorithms)
        config.yml                resolved hyperparameters, env kwargs, seeds, package versions, git commit
        <env_name>/               rl_zoo3's records: config.yml (hyperparameters), args.yml, command.txt
        *.monitor.csv             SB3 Monitor (stacked algorithms: one team row per episode and env copy;
                                  agents-as-envs algorithms: VecMonitor, one row per agent and episode)
        evaluations.npz           SB3 EvalCallback's (timesteps, results, ep_lengths, successes)
        eval_metrics.csv          EVAL_METRICS_COLUMNS, one row per evaluation: the learning curve (MCR
                                  against environment steps, one deterministic episode per validation seed)
        episodes.csv              EPISODE_COLUMNS, one row per finished training episode of the team
        checkpoints/              checkpoint_<steps>/ folders (--checkpoint-freq; the last two), for --resume
        rl_model_<steps>_steps.zip  snapshots (--save-freq, all kept), for --load-checkpoint, --select-checkpoint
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
import os
import platform
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rl_zoo3.utils import get_latest_run_id
from stable_baselines3.common.base_class import BaseAlgorithm

from pemaddpg_zoo import snapshots
from pemaddpg_zoo.episodes import EPISODE_COLUMNS
from pemaddpg_zoo.hyperparams import REPO_ROOT, literal_repr

# Re-exported: the zoo's scripts load model files as runs.load_model_file, runs.load_policy_zip, ...
from pemaddpg_zoo.model_files import (  # noqa: F401
    POLICY_ONLY_ENTRY,
    load_model_file,
    load_policy_zip,
    read_policy_only_info,
)
from pemaddpg_zoo.registry import env_name

# Re-exported: train.py, callbacks.py and the results' scripts read the seed blocks as runs.EVAL_SEEDS, ...
from pemaddpg_zoo.seeds import EVAL_SEEDS, MAX_TRAIN_SEED, VALIDATION_SEED, validation_seeds  # noqa: F401

#: The run folder's checkpoints (``--checkpoint-freq``), read by ``--resume`` and ``compare.py``.
CHECKPOINT_DIR = "checkpoints"
DEFAULT_CHECKPOINT_FREQ = 10_000
#: The packages whose versions ``config.yml`` records.
VERSIONED_PACKAGES = (
    "sb3-pemaddpg",
    "stable_baselines3",
    "rl_zoo3",
    "torch",
    "numpy",
    "gymnasium",
    "pettingzoo",
    "supersuit",
)


def training_seed(seed: int, n_envs: int) -> int:
    """``--seed`` (``< 0``: a random one) checked: training seeds stay apart from the validation and evaluation ones."""
    if seed < 0:
        return int(np.random.randint(0, MAX_TRAIN_SEED - n_envs))
    if seed + n_envs > MAX_TRAIN_SEED:
        raise ValueError(
            f"--seed {seed}: training seeds (seed + env copy) must stay below {MAX_TRAIN_SEED}, apart from the "
            f"validation ({VALIDATION_SEED}...) and evaluation ({EVAL_SEEDS[0]}...) seeds."
        )
    return seed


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


def run_model_name(env_id: str, best: bool = False, checkpoint: int | None = None) -> str:
    """
    :param env_id: the env id
    :param best: the best validation model (``best_model.zip``)
    :param checkpoint: the model snapshot at this many environment steps (``rl_model_<steps>_steps.zip`` of
        ``train.py --save-freq``; rl-zoo's ``--load-checkpoint``)
    :return: the file name, in its run folder, of the final model or the one named
    """
    if best and checkpoint is not None:
        raise ValueError("--load-best and --load-checkpoint name two different models: pass one of them.")
    if checkpoint is not None:
        return f"rl_model_{checkpoint}_steps.zip"
    return "best_model.zip" if best else f"{env_name(env_id)}.zip"


def load_model(
    run_dir: str | Path, algo: str, env_id: str, best: bool = False, device: str = "auto", checkpoint: int | None = None
) -> BaseAlgorithm:
    """
    Load the final model of a run, its best one or one of its snapshots (:func:`run_model_name`).

    :param run_dir: the run folder
    :param algo: the algorithm that trained it
    :param env_id: the env id
    :param best: load ``best_model.zip`` instead of ``<env_name>.zip``
    :param device: the torch device
    :param checkpoint: load the snapshot at this many environment steps instead
    :return: the model (no env attached)
    """
    path = Path(run_dir) / run_model_name(env_id, best, checkpoint)
    if not path.is_file():
        hint = " (the run did not evaluate during training: drop --load-best)" if best else ""
        if checkpoint is not None:
            hint = f" (its snapshots: {snapshots.snapshot_steps(run_dir) or 'none; train with --save-freq'})"
        raise FileNotFoundError(f"No model at {path}{hint}.")
    return load_model_file(path, algo, device)


def add_run_arguments(parser: argparse.ArgumentParser, default_env: str) -> None:
    """How a script names a trained run of ``--algo`` on ``--env``: rl-zoo's ``-f``/``--exp-id``, or ``--run-dir``;
    ``--load-best``, ``--load-checkpoint`` or ``--select-checkpoint`` (:func:`load_trained_run` reads them).

    :param parser: the script's parser
    :param default_env: the env id when neither ``--env`` nor the run (or model) names one (:func:`settle_env`)
    """
    parser.add_argument(
        "--env",
        type=str,
        default=None,
        help=f"env id, as trained (default: the one the run's config.yml or the model zip records; else {default_env})",
    )
    parser.set_defaults(default_env=default_env)
    parser.add_argument("-f", "--folder", type=str, default="logs", help="the log folder of train.py")
    parser.add_argument("--exp-id", type=int, default=0, help="run number (0: the latest)")
    parser.add_argument("--run-dir", type=str, default=None, help="the run folder itself (instead of -f/--exp-id)")
    parser.add_argument("--load-best", action="store_true", help="take best_model.zip instead of the final model")
    parser.add_argument(
        "--load-checkpoint",
        type=int,
        default=None,
        metavar="STEPS",
        help="take the snapshot at STEPS environment steps (rl_model_<STEPS>_steps.zip of "
        "train.py --save-freq) instead of the final model",
    )
    metrics = snapshots.SELECTION_METRICS
    parser.add_argument(
        "--select-checkpoint",
        type=str,
        default=None,
        choices=metrics,
        metavar="METRIC",
        help="take the snapshot at the evaluation during training with the highest validation "
        f"METRIC (one of {', '.join(metrics)}; ties: the higher mean reward) instead of the "
        "final model; needs snapshots at the evaluations (train.py --save-freq)",
    )


@dataclass
class TrainedRun:
    """
    A run's model and settings.

    :param run_dir: the run folder
    :param config: its ``config.yml`` (``{}`` without one)
    :param model_name: the model's file name in the run folder
    :param model: the model (no env attached)
    :param selected: how the snapshot was selected (``--select-checkpoint``), else None
    """

    run_dir: Path
    config: dict[str, Any]
    model_name: str
    model: BaseAlgorithm
    selected: snapshots.SelectedCheckpoint | None = None


def load_trained_run(args: argparse.Namespace, device: str = "auto") -> TrainedRun:
    """
    The run that ``args.algo``, ``args.env`` and the flags of :func:`add_run_arguments` name, its model loaded.

    :param args: the parsed command line
    :param device: the torch device
    """
    if args.run_dir:
        run_dir = Path(args.run_dir)
    else:
        run_dir = find_run_dir(args.folder, args.algo, args.env or args.default_env, args.exp_id)
    config_path = run_dir / "config.yml"
    config = (yaml.safe_load(config_path.read_text()) if config_path.is_file() else None) or {}
    settle_env(args, config.get("env"), str(run_dir))
    if config.get("algo") not in (None, args.algo):
        trained_by = config["algo"]
        raise ValueError(f"{run_dir} was trained by {trained_by}, not --algo {args.algo}: pass --algo {trained_by}.")
    checkpoint, selected = args.load_checkpoint, None
    if args.select_checkpoint is not None:
        if args.load_best or checkpoint is not None:
            raise ValueError("--select-checkpoint chooses the model itself: drop --load-best and --load-checkpoint.")
        selected = snapshots.select_checkpoint(run_dir, args.select_checkpoint)
        checkpoint = selected.steps
        print(f"Selected {selected.describe()}.", flush=True)
    model = load_model(run_dir, args.algo, args.env, best=args.load_best, device=device, checkpoint=checkpoint)
    return TrainedRun(run_dir, config, run_model_name(args.env, args.load_best, checkpoint), model, selected)


def settle_env(args: argparse.Namespace, trained_env: str | None, source: str) -> str:
    """
    Set ``args.env`` to the env that ``source`` was trained on when ``--env`` was not given (a v2 run's snapshots
    would otherwise be flown on the default task without a word), and refuse an ``--env`` that names another.

    :param args: the parsed command line (``env``, ``default_env`` of :func:`add_run_arguments`)
    :param trained_env: the env id that the run's ``config.yml`` or the model zip records (``None``: unknown)
    :param source: the run folder or model file, for the error message
    :return: the env id, also set as ``args.env``
    """
    if args.env is None:
        args.env = trained_env or args.default_env
    elif trained_env is not None and args.env != trained_env:
        raise ValueError(
            f"{source} was trained on {trained_env}, not --env {args.env}: drop --env (the trained one is the default) "
            f"or pass --env {trained_env}; other task settings go in --env-kwargs."
        )
    return args.env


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


def recorded_hyperparams(hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The hyperparameters as ``config.yml`` keeps them: kwargs dicts as :func:`literal_repr` strings, so that
    ``-i`` reads them back with :func:`literal_value` (classes included)."""
    out = dict(hyperparams)
    for key in ("policy_kwargs", "replay_buffer_kwargs"):
        if isinstance(out.get(key), dict):
            out[key] = literal_repr(out[key])
    return out


def read_config(path: Path) -> dict[str, Any]:
    """A run's ``config.yml`` (safe YAML: no Python objects)."""
    try:
        config = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise ValueError(f"{path} is not valid YAML ({error}).") from None
    if not isinstance(config, dict) or not isinstance(config.get("hyperparams", {}), dict):
        raise ValueError(f"{path} is not a zoo run's config.yml (a mapping with 'hyperparams').")
    return config


def copy_previous_episodes(previous_dir: Path, run_dir: Path, up_to_timesteps: int) -> tuple[int, float]:
    """Start a run's ``episodes.csv`` with the rows of ``previous_dir``'s up to the step counter (a run trained
    on with ``-i``, or a run resumed in its own folder); returns the episode count and wall time so far."""
    rows = keep_rows_up_to(previous_dir / "episodes.csv", run_dir / "episodes.csv", up_to_timesteps, EPISODE_COLUMNS)
    return len(rows), float(rows[-1]["wall_time_s"]) if rows else 0.0


def resume_target(resume: str, log_folder: str, algo: str, env_id: str) -> tuple[Path, Path]:
    """
    The run folder and checkpoint that ``--resume`` names: a run folder (its latest checkpoint), a checkpoint
    folder inside one, or an exp id of ``-f``/``--algo``/``--env``.
    """
    from sb3_pemaddpg.common.checkpoints import PROGRESS_FILE, list_checkpoints

    path = find_run_dir(log_folder, algo, env_id, int(resume)) if resume.isdigit() else Path(resume)
    if (path / PROGRESS_FILE).is_file():
        return path.parent.parent, path
    # Said before looking for checkpoints: a finished run has none left without --keep-checkpoints.
    if (path / "training_complete.json").is_file():
        raise ValueError(f"--resume {resume!r}: {path} finished its training; train on with -i and -n.")
    found = list_checkpoints(path / CHECKPOINT_DIR)
    if not (path / "config.yml").is_file() or not found:
        raise FileNotFoundError(
            f"--resume {resume!r}: {path} is not a run folder with checkpoints ({CHECKPOINT_DIR}/checkpoint_*, written "
            "with --checkpoint-freq) nor one of its checkpoints."
        )
    return path, found[-1]


#: A warm-started run's demonstration buffer, saved beside its model (without ``--save-replay-buffer``).
DEMONSTRATIONS_FILE = "demonstration_buffer.pkl"


def save_model_files(model: BaseAlgorithm, run_dir: Path, env_id: str, save_replay_buffer: bool, verbose: int) -> None:
    """
    The end of a training: ``<env>.zip``, and the replay buffer (``--save-replay-buffer``) or a warm start's
    demonstrations, which ``-i`` needs to keep the anchor.

    :param model: the trained model
    :param run_dir: the run folder
    :param env_id: the env id (its name, without a ``module:`` prefix, names the file)
    :param save_replay_buffer: also save the replay buffer (the demonstrations are saved beside it)
    :param verbose: 1 says where the model went
    """
    # An explicit suffix: SB3 adds none to names with a dot (module:factory env ids).
    path = run_dir / f"{env_name(env_id)}.zip"
    model.save(path)
    if save_replay_buffer and hasattr(model, "save_replay_buffer"):
        model.save_replay_buffer(run_dir / "replay_buffer.pkl")
    elif getattr(model, "demonstration_buffer", None) is not None:
        model.save_demonstration_buffer(run_dir / DEMONSTRATIONS_FILE)  # type: ignore[attr-defined]
    if verbose > 0:
        print(f"Saved the model to {path}", flush=True)


def move_monitor_files(run_dir: Path, steps: int) -> None:
    """Keep a resumed run's Monitor files beside the new ones (SB3's Monitor truncates its file):
    ``0.monitor.csv`` -> ``0.before_<steps>.monitor.csv``, which SB3's ``load_results`` reads with the rest."""
    for path in run_dir.glob("*.monitor.csv"):
        stem = path.name[: -len(".monitor.csv")]
        if ".before_" not in stem:
            path.rename(run_dir / f"{stem}.before_{steps}.monitor.csv")


def checkpoint_freq(requested: int | None, model_cls: type) -> int:
    """``--checkpoint-freq`` (``requested``, ``None``: the default) in env steps (0: off); on-policy algorithms
    (no replay buffer) have none."""
    resumable = hasattr(model_cls, "save_replay_buffer")
    if requested is None:
        return DEFAULT_CHECKPOINT_FREQ if resumable else 0
    if requested > 0 and not resumable:
        raise ValueError(
            f"--checkpoint-freq: {model_cls.__name__} has no replay buffer to checkpoint (off-policy algorithms only); "
            "use --save-freq for model snapshots."
        )
    return max(requested, 0)
