"""Hyperparameter search with Optuna: storage, samplers, pruners, the trial objective, reports and plots.

``train.py -optimize`` delegates here (rl-baselines3-zoo's flags, same meaning); ``sensitivity.py`` reuses
the storage, the objective and the runner with its own grid. Optuna is the scheduler: every worker process
(on one machine or many) runs ``study.optimize`` on one shared RDB storage.

- Storage: ``sqlite:///<log folder>/study.db`` by default, or any SQLAlchemy URL (PostgreSQL for many
  machines) from ``--storage`` or, to keep a password out of the command line, the environment variable
  ``SB3_PEMADDPG_STORAGE`` (:data:`STORAGE_ENV`); passwords are redacted wherever a URL or command is
  recorded (study attributes, reports, logs). Always an ``RDBStorage`` with a heartbeat, so that a worker
  killed mid-trial leaves a trial that the next worker to start a trial marks FAIL and re-queues
  (``RetryHeartbeatStaleTrialCallback``, Optuna 5's name for ``RetryFailedTrialCallback``).
- A trial that raises, or whose metric is NaN or infinite, is recorded as FAIL and the study goes on; it
  is never turned into "pruned" (rl_zoo3 prunes on ``ValueError``/``AssertionError``, which hides bugs).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import socket
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import optuna
import sqlalchemy.exc
import yaml
from optuna.pruners import BasePruner, MedianPruner, NopPruner, SuccessiveHalvingPruner
from optuna.samplers import BaseSampler, GridSampler, QMCSampler, RandomSampler, TPESampler
from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback
from optuna.study import MaxTrialsCallback
from optuna.trial import FrozenTrial, TrialState
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from pemaddpg_zoo import hyperparams_opt, registry, runs
from pemaddpg_zoo.callbacks import MetricsEvalCallback
from pemaddpg_zoo.commandline import command_line, redact_credentials, set_num_threads
from pemaddpg_zoo.hyperparams import check_hyperparams, create_model, parse_kwargs, resolve_hyperparams

SAMPLERS = ("tpe", "random", "qmc", "grid")
PRUNERS = ("median", "halving", "none")
METRICS = ("reward", "mcr")
#: Below this many evaluation episodes a success rate moves in steps too coarse to rank trials by.
MIN_MCR_EPISODES = 20
#: Trial states that count towards ``--max-total-trials`` (running ones too, as rl-zoo does, so that
#: workers do not overshoot by one trial each).
COUNTED_STATES = (TrialState.COMPLETE, TrialState.RUNNING, TrialState.PRUNED)

#: ``trial -> (hyperparams, seed)``: what a trial trains (sampled, or a grid point).
TrialSetup = Callable[[optuna.Trial], "tuple[dict[str, Any], int | None]"]


#: The environment variable that gives the storage URL when ``--storage`` does not: a password in it stays
#: out of the command line (``ps``, shell history) and out of every recorded command.
STORAGE_ENV = "SB3_PEMADDPG_STORAGE"
STORAGE_HELP = (f"database URL shared by all workers, e.g. postgresql+psycopg2://user:password@host/db; better "
                f"in the environment variable {STORAGE_ENV}, which keeps the password out of the command line "
                "(default: sqlite:///<log folder>/study.db)")  # fmt: skip


# --------------------------------------------------------------------------------------------- storage
def default_storage_url(log_folder: str) -> str:
    """The SQLite file a study lives in when no ``--storage`` is given."""
    return f"sqlite:///{os.path.abspath(os.path.join(log_folder, 'study.db'))}"


def storage_url(url: str | None, log_folder: str) -> str:
    """
    :param url: ``--storage`` (``None``: not given)
    :param log_folder: where the default SQLite file goes
    :return: ``url``, else ``$SB3_PEMADDPG_STORAGE``, else the default SQLite file
    """
    return url or os.environ.get(STORAGE_ENV) or default_storage_url(log_folder)


def make_storage(
    url: str | None,
    log_folder: str,
    heartbeat_interval: int = 60,
    grace_period: int | None = None,
    max_retry: int | None = 3,
) -> RDBStorage:
    """
    An RDB storage with a heartbeat: a trial whose worker stops beating for ``grace_period`` seconds is
    marked FAIL by the next worker that starts a trial, and re-queued up to ``max_retry`` times.

    :param url: a SQLAlchemy URL (``sqlite:///...``, ``postgresql+psycopg2://user@host/db``); ``None``:
        ``$SB3_PEMADDPG_STORAGE``, else ``sqlite:///<log_folder>/study.db``
    :param log_folder: where the default SQLite file goes
    :param heartbeat_interval: seconds between a running trial's heartbeats
    :param grace_period: seconds without a heartbeat before a trial is stale (``None``: twice the interval)
    :param max_retry: how many times a stale trial is re-queued (``None``: always)
    :return: the storage
    """
    if heartbeat_interval < 1:
        raise ValueError(f"--heartbeat-interval must be >= 1 second, got {heartbeat_interval}.")
    if grace_period is not None and grace_period <= heartbeat_interval:
        raise ValueError(
            f"--heartbeat-grace-period ({grace_period} s) must exceed --heartbeat-interval ({heartbeat_interval} s), "
            "or every live trial would look stale."
        )
    url = storage_url(url, log_folder)
    if url == default_storage_url(log_folder):
        os.makedirs(log_folder, exist_ok=True)
    elif "://" not in url:
        raise ValueError(
            f"--storage (or ${STORAGE_ENV}) {redact_credentials(url)!r} is not a database URL. Pass e.g. "
            "sqlite:///path/study.db or "
            "postgresql+psycopg2://user:password@host:5432/db (journal files are not supported: in Optuna 5 only "
            "RDB storages have the heartbeat that recovers the trials of killed workers)."
        )
    engine_kwargs: dict[str, Any] = {}
    if url.startswith("sqlite"):
        # Several processes on one SQLite file wait for its lock instead of failing at once.
        engine_kwargs["connect_args"] = {"timeout": 60}
    else:
        # Servers drop idle connections (a trial can train for hours between two queries).
        engine_kwargs["pool_pre_ping"] = True
    for attempt in range(5):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return RDBStorage(
                    url,
                    engine_kwargs=engine_kwargs,
                    heartbeat_interval=heartbeat_interval,
                    grace_period=grace_period,
                    heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=max_retry),
                )
        except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.OperationalError, sqlalchemy.exc.ProgrammingError):
            # Workers started together on a new database race to create Optuna's tables ("already exists",
            # duplicate version row); the loser finds them made on its next try.
            if attempt == 4:
                raise
            time.sleep(0.5 + attempt)
    raise AssertionError("unreachable")


def make_sampler(name: str, seed: int | None = None, n_startup_trials: int = 10,
                 grid: dict[str, Sequence[Any]] | None = None) -> BaseSampler:  # fmt: skip
    """
    :param name: one of :data:`SAMPLERS`
    :param seed: the sampler's seed
    :param n_startup_trials: random trials before TPE models the space
    :param grid: the search space of ``"grid"``: parameter -> values
    :return: the sampler
    """
    if name == "tpe":
        # multivariate as rl-zoo; constant_liar (the default) keeps parallel workers apart.
        return TPESampler(n_startup_trials=n_startup_trials, seed=seed, multivariate=True)
    if name == "random":
        return RandomSampler(seed=seed)
    if name == "qmc":
        return QMCSampler(seed=seed, scramble=True, warn_independent_sampling=False)
    if name == "grid":
        if not grid:
            raise ValueError("--sampler grid needs the grid: --grid KEY=V1,V2 [KEY=V1,V2 ...].")
        return GridSampler(dict(grid), seed=seed)
    raise ValueError(f"Unknown sampler {name!r}; choose from {', '.join(SAMPLERS)}.")


def make_pruner(name: str, n_startup_trials: int = 5, n_evaluations: int = 2) -> BasePruner:
    """
    rl-zoo's pruners: the median rule after ``n_startup_trials`` trials and a third of the evaluations,
    successive halving, or none.

    :param name: one of :data:`PRUNERS`
    :param n_startup_trials: trials that are never pruned (median)
    :param n_evaluations: evaluations per trial
    :return: the pruner
    """
    if name == "median":
        return MedianPruner(n_startup_trials=n_startup_trials, n_warmup_steps=n_evaluations // 3)
    if name == "halving":
        return SuccessiveHalvingPruner(min_resource=1, reduction_factor=4, min_early_stopping_rate=0)
    if name == "none":
        return NopPruner()
    raise ValueError(f"Unknown pruner {name!r}; choose from {', '.join(PRUNERS)}.")


def parse_grid(items: Sequence[str] | None) -> dict[str, list[Any]]:
    """
    ``["learning_rate=1e-4,3e-4", "net_arch=small,big"]`` -> ``{"learning_rate": [1e-4, 3e-4], ...}``; values
    are read as YAML scalars (numbers, booleans, strings).

    :param items: ``KEY=V1,V2,...`` strings
    :return: the grid
    """
    grid: dict[str, list[Any]] = {}
    for item in items or []:
        key, sep, values = item.partition("=")
        if not sep or not key or not values:
            raise ValueError(f"Malformed grid entry {item!r}: expected KEY=V1,V2,...")
        parsed = [yaml.safe_load(value) for value in values.split(",")]
        for value in parsed:
            if not isinstance(value, (str, int, float, bool)):
                raise ValueError(f"Grid entry {item!r}: {value!r} is not a number, boolean or string.")
        grid[key] = parsed
    return grid


# ------------------------------------------------------------------------------------------- objective
@dataclass
class TrialModel:
    """
    What a trial trains and evaluates.

    :param model: the model, built on its training env
    :param eval_env: the evaluation env
    :param agents_per_step: SB3 timesteps per environment step (``n_agents`` for agents-as-envs VecEnvs)
    """

    model: BaseAlgorithm
    eval_env: VecEnv
    agents_per_step: int = 1


#: ``(hyperparams, seed) -> TrialModel``: builds one trial's model and evaluation env.
ModelBuilder = Callable[[dict[str, Any], "int | None"], TrialModel]


class TrialEvalCallback(MetricsEvalCallback):
    """
    The zoo's evaluation (seeded episodes, six metrics) that reports the metric to the trial every
    ``eval_freq`` calls and stops training when the pruner says so (rl_zoo3's callback of the same name,
    with a choice of metric). A metric that is not finite raises, so the trial is FAIL, not pruned.

    :param eval_env: the evaluation env
    :param trial: the Optuna trial
    :param metric: ``"reward"`` (mean episode reward) or ``"mcr"`` (mission completion rate in %: the
        share of evaluation episodes whose last info says ``is_success``)
    :param n_evaluations: the trial's number of evaluations: the last one is never pruned (the trial has
        done all its work then; pruning it would only throw its result away). ``None``: any may be pruned
    :param kwargs: the arguments of :class:`callbacks.MetricsEvalCallback`
    """

    def __init__(
        self,
        eval_env: VecEnv,
        trial: optuna.Trial,
        metric: str = "reward",
        n_evaluations: int | None = None,
        **kwargs: Any,
    ):
        if metric not in METRICS:
            raise ValueError(f"Unknown metric {metric!r}; choose from {', '.join(METRICS)}.")
        super().__init__(eval_env, **kwargs)
        self.trial, self.metric, self.n_evaluations = trial, metric, n_evaluations
        self.eval_idx = 0
        self.last_value = float("nan")
        self.is_pruned = False

    def _metric_value(self) -> float:
        if self.metric == "reward":
            return float(self.last_mean_reward)
        if not self._is_success_buffer:
            raise ValueError("The metric mcr needs the env to report `is_success` in the last info of each episode.")
        return 100.0 * float(np.mean(self._is_success_buffer))

    def _on_step(self) -> bool:
        if self.eval_freq <= 0 or self.n_calls % self.eval_freq != 0:
            return True
        super()._on_step()
        value = self._metric_value()
        if not math.isfinite(value):
            raise FloatingPointError(
                f"Trial {self.trial.number}: the evaluation {self.metric} is {value} after {self.num_timesteps} steps."
            )
        self.eval_idx += 1
        self.last_value = value
        self.trial.report(value, self.eval_idx)
        last = self.n_evaluations is not None and self.eval_idx >= self.n_evaluations
        if not last and self.trial.should_prune():
            self.is_pruned = True
            return False
        return True


@dataclass
class Objective:
    """
    One trial: set it up (sample or grid point), build the model, train with evaluations, return the last
    evaluation's metric.

    :param setup: ``trial -> (hyperparams, seed)``
    :param build: ``(hyperparams, seed) -> TrialModel``
    :param n_timesteps: environment steps per trial
    :param n_evaluations: evaluations per trial (the pruner's steps)
    :param n_eval_episodes: episodes per evaluation
    :param metric: ``"reward"`` or ``"mcr"``
    :param optimization_log_path: per-trial folders ``trial_<n>`` with evaluations and best model
    :param verbose: print each trial's hyperparameters
    :param worker: this worker's name in the trials' user attributes (host:pid)
    """

    setup: TrialSetup
    build: ModelBuilder
    n_timesteps: int
    n_evaluations: int = 2
    n_eval_episodes: int = 5
    metric: str = "reward"
    optimization_log_path: str | None = None
    verbose: int = 1
    worker: str = field(default_factory=lambda: f"{socket.gethostname()}:{os.getpid()}")

    def __call__(self, trial: optuna.Trial) -> float:
        trial.set_user_attr("worker", self.worker)
        hyperparams, seed = self.setup(trial)
        trial.set_user_attr("seed", seed)
        trial.set_user_attr("hyperparams", runs.plain_data(hyperparams))
        if self.verbose:
            print(f"Trial {trial.number} ({self.worker}): {json.dumps(runs.plain_data(hyperparams))}", flush=True)
        built = self.build(hyperparams, seed)
        model, per_step = built.model, built.agents_per_step
        keep = self.optimization_log_path is not None
        # MetricsEvalCallback keeps its results only with a log path: a scratch folder when none is asked for.
        scratch = None if keep else tempfile.TemporaryDirectory(prefix="optuna_trial_")
        path = os.path.join(self.optimization_log_path, f"trial_{trial.number}") if keep else scratch.name  # type: ignore[union-attr,arg-type]
        n_copies = max(model.get_env().num_envs // per_step, 1)  # type: ignore[union-attr]
        # rl-zoo's spacing: n_evaluations evaluations over the trial, in calls of the vectorized env.
        eval_freq = max(self.n_timesteps // (self.n_evaluations * n_copies), 1)
        callback = TrialEvalCallback(built.eval_env, trial, self.metric, self.n_evaluations, agents_per_step=per_step,
                                     n_eval_episodes=self.n_eval_episodes, eval_freq=eval_freq,
                                     log_path=os.path.join(path, "evaluations"),
                                     best_model_save_path=path if keep else None, deterministic=True,
                                     verbose=1 if self.verbose >= 2 else 0)  # fmt: skip
        start = time.perf_counter()
        try:
            model.learn(self.n_timesteps * per_step, callback=callback)
        finally:
            callback.on_training_end()  # closes eval_metrics.csv also when training raised
            model.get_env().close()  # type: ignore[union-attr]
            built.eval_env.close()
            if scratch is not None:
                scratch.cleanup()
        trial.set_user_attr("wall_s", round(time.perf_counter() - start, 2))
        if callback.is_pruned:
            raise optuna.TrialPruned()
        if callback.eval_idx == 0:
            raise RuntimeError(
                f"Trial {trial.number} ended after {model.num_timesteps // per_step} steps without an evaluation "
                f"(one every {eval_freq} calls): raise n_timesteps or lower --n-evaluations."
            )
        return callback.last_value


def sampled_setup(algo: str, base: dict[str, Any], seed: int | None = None,
                  grid: dict[str, Sequence[Any]] | None = None) -> TrialSetup:  # fmt: skip
    """
    Trials of a search: the algo's search space (or a ``grid`` of overrides) laid over ``base``. With a
    ``seed``, trial ``n`` trains with seed ``seed + n``; without one, unseeded (as rl-zoo).

    :param algo: the algo
    :param base: its resolved hyperparameters (YAML entry with ``policy_kwargs`` as a dict)
    :param seed: the base seed
    :param grid: the grid sampler's search space (then the algo's space is not used)
    :return: the setup function
    """
    sampler = hyperparams_opt.get_sampler(algo)

    def setup(trial: optuna.Trial) -> tuple[dict[str, Any], int | None]:
        if grid:
            overrides = {key: trial.suggest_categorical(key, list(values)) for key, values in grid.items()}
            hyperparams = hyperparams_opt.apply_overrides(base, overrides)
        else:
            hyperparams = hyperparams_opt.merge_hyperparams(base, sampler(trial))
        return hyperparams, None if seed is None else seed + trial.number

    return setup


# ---------------------------------------------------------------------------------------------- runner
class StopAfterConsecutiveFailures:
    """
    Stop this worker after ``limit`` failed trials in a row: a broken set-up must not spin forever under
    ``--max-total-trials`` (failed trials do not count towards it).

    :param limit: failures in a row
    """

    def __init__(self, limit: int = 10):
        self.limit, self.count = limit, 0

    def __call__(self, study: optuna.Study, trial: FrozenTrial) -> None:
        self.count = self.count + 1 if trial.state == TrialState.FAIL else 0
        if self.count >= self.limit:
            warnings.warn(f"{self.limit} trials failed in a row; this worker stops.", stacklevel=1)
            study.stop()


def check_study_settings(study: optuna.Study, settings: dict[str, Any]) -> None:
    """
    Record ``settings`` on a new study; refuse to continue a study made with other settings (an algo,
    env, metric or budget of their own would make its trials incomparable).

    :param study: the study
    :param settings: JSON-able values
    """
    stored = study.user_attrs.get("settings")
    if stored is None:
        study.set_user_attr("settings", settings)
        return
    differ = {key: (stored.get(key), value) for key, value in settings.items() if stored.get(key) != value}
    if differ:
        details = "; ".join(f"{key}: study has {old!r}, this run {new!r}" for key, (old, new) in differ.items())
        raise ValueError(f"Study {study.study_name!r} was made with other settings ({details}). "
                         "Use another --study-name or the same settings.")  # fmt: skip


def run_study(
    study: optuna.Study,
    objective: Callable[[optuna.Trial], float],
    n_trials: int | None = None,
    max_total_trials: int | None = None,
    n_jobs: int = 1,
    max_consecutive_failures: int = 10,
) -> bool:
    """
    ``study.optimize`` with rl-zoo's semantics: ``n_trials`` more trials in this worker, or, with
    ``max_total_trials``, trials until the study (all workers) holds that many complete, pruned or running
    ones. Exceptions fail their trial only; Ctrl-C (or SIGTERM) stops the worker.

    :param study: the study
    :param objective: the objective
    :param n_trials: trials this worker runs (ignored with ``max_total_trials``)
    :param max_total_trials: the study's total budget
    :param n_jobs: threads in this process
    :param max_consecutive_failures: stop the worker after this many failures in a row
    :return: whether an interrupt stopped it (the caller still writes its report, then exits with 130)
    """
    if n_jobs < 1:
        raise ValueError(f"--n-jobs must be >= 1, got {n_jobs}.")
    callbacks: list[Callable[[optuna.Study, FrozenTrial], None]] = [
        StopAfterConsecutiveFailures(max_consecutive_failures)
    ]
    if max_total_trials is not None:
        if max_total_trials < 1:
            raise ValueError(f"--max-total-trials must be >= 1, got {max_total_trials}.")
        # A dead worker's stale trial would count as running and could end the study before it is retried.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)
        counted = len(study.get_trials(deepcopy=False, states=COUNTED_STATES))
        if counted >= max_total_trials:
            print(f"Study {study.study_name!r} already has {counted} trials >= --max-total-trials {max_total_trials}.")
            return False
        callbacks.append(MaxTrialsCallback(max_total_trials, states=COUNTED_STATES))
        n_trials = None
    elif n_trials is None or n_trials < 1:
        raise ValueError(f"--n-trials must be >= 1, got {n_trials}.")
    try:
        study.optimize(objective, n_trials=n_trials, n_jobs=n_jobs, catch=(Exception,), callbacks=callbacks,
                       gc_after_trial=True)  # fmt: skip
    except KeyboardInterrupt:
        print("Interrupted: the trial in progress is lost, the finished ones are in the storage.")
        return True
    return False


# --------------------------------------------------------------------------------------------- reports
def write_trials_csv(study: optuna.Study, path: str) -> None:
    """One row per trial: number, state, value, duration, params, user attributes (no pandas needed)."""
    trials = study.get_trials(deepcopy=False)
    params = sorted({name for t in trials for name in t.params})
    attrs = sorted({name for t in trials for name in t.user_attrs if name != "hyperparams"})
    with open(path, "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["number", "state", "value", "duration_s", *params, *(f"user_{a}" for a in attrs)])
        for t in trials:
            duration = t.duration.total_seconds() if t.duration is not None else ""
            row = [t.number, t.state.name, "" if t.value is None else t.value, duration]
            writer.writerow(row + [t.params.get(p, "") for p in params] + [t.user_attrs.get(a, "") for a in attrs])


def state_counts(study: optuna.Study) -> dict[str, int]:
    """How many trials are in each state."""
    counts: dict[str, int] = {}
    for t in study.get_trials(deepcopy=False):
        counts[t.state.name] = counts.get(t.state.name, 0) + 1
    return counts


def plot_study(study: optuna.Study, folder: str) -> list[str]:
    """
    Optuna's matplotlib plots: optimization history, intermediate values (what the pruner saw) and, with
    two or more complete trials, fANOVA parameter importances.

    :param study: the study
    :param folder: where the PNGs go
    :return: the file names written
    """
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as ovm

    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    plots: list[tuple[str, Callable[[], Any]]] = [
        ("optimization_history.png", lambda: ovm.plot_optimization_history(study)),
        ("intermediate_values.png", lambda: ovm.plot_intermediate_values(study)),
    ]
    varied = {name for t in complete for name in t.params if len({str(u.params.get(name)) for u in complete}) > 1}
    if len(complete) >= 2 and varied:
        plots.append(("param_importances.png", lambda: ovm.plot_param_importances(study)))
    written = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        for name, plot in plots:
            axes = plot()
            axes.figure.set_size_inches(8, 5)
            axes.figure.tight_layout()
            axes.figure.savefig(os.path.join(folder, name), dpi=100)
            plt.close(axes.figure)
            written.append(name)
    return written


def write_report(study: optuna.Study, folder: str, title: str, plots: bool = True) -> str:
    """
    ``trials.csv``, ``best_hyperparams.yml`` (ready for ``hyperparams/<algo>.yml``), the plots and
    ``report.md`` in ``folder``.

    :param study: the study
    :param folder: the output folder
    :param title: the report's title
    :param plots: draw the plots
    :return: the report's path
    """
    os.makedirs(folder, exist_ok=True)
    write_trials_csv(study, os.path.join(folder, "trials.csv"))
    counts = state_counts(study)
    summary = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
    lines = [f"# {title}", "", f"Study `{study.study_name}`: {summary}", ""]
    settings = study.user_attrs.get("settings")
    if settings:
        lines += ["Settings: " + ", ".join(f"{k}={v}" for k, v in settings.items()), ""]
    if "command" in study.user_attrs:  # redacted when recorded; again for studies recorded before that
        lines += [f"Command (first worker): `{redact_credentials(study.user_attrs['command'])}`", ""]
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if complete:
        best = study.best_trial
        lines += [f"## Best trial: #{best.number}, value {best.value:.4g}", "", "| param | value |", "| --- | --- |"]
        lines += [f"| {name} | {value} |" for name, value in best.params.items()]
        with open(os.path.join(folder, "best_hyperparams.yml"), "w") as file:
            yaml.safe_dump(best.user_attrs.get("hyperparams", {}), file, sort_keys=True)
        lines += ["", "Its full hyperparameters: `best_hyperparams.yml`.", ""]
        top = sorted(complete, key=lambda t: t.value, reverse=study.direction.name == "MAXIMIZE")[:10]
        lines += ["## Top trials", "", "| # | value | duration (s) | worker |", "| --- | --- | --- | --- |"]
        for t in top:
            duration = f"{t.duration.total_seconds():.1f}" if t.duration is not None else ""
            lines.append(f"| {t.number} | {t.value:.4g} | {duration} | {t.user_attrs.get('worker', '')} |")
    else:
        lines += ["No trial has completed yet.", ""]
    if plots:
        lines += [""] + [f"![{name}]({name})" for name in plot_study(study, folder)]
    path = os.path.join(folder, "report.md")
    with open(path, "w") as file:
        file.write("\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------------------------------------------- CLI
def add_optuna_arguments(parser: argparse.ArgumentParser) -> None:
    """The search flags of ``train.py`` (rl-baselines3-zoo's names and meanings, plus storage heartbeats)."""
    group = parser.add_argument_group("hyperparameter optimization (Optuna)")
    group.add_argument("-optimize", "--optimize-hyperparameters", action="store_true", default=False,
                       help="Run a hyperparameter search instead of one training")
    group.add_argument("--n-trials", type=int, default=500, help="Trials this worker runs (rl-zoo: per worker)")
    group.add_argument("--max-total-trials", type=int, default=None,
                       help="Trials of the whole study, over all workers (complete, pruned and running ones count); "
                            "replaces --n-trials")
    group.add_argument("--n-jobs", type=int, default=1, help="Parallel trials (threads) in this process")
    group.add_argument("--sampler", type=str, default="tpe", choices=SAMPLERS, help="Optuna sampler")
    group.add_argument("--pruner", type=str, default="median", choices=PRUNERS, help="Optuna pruner")
    group.add_argument("--n-startup-trials", type=int, default=10, help="Trials before TPE and the pruner act")
    group.add_argument("--n-evaluations", type=int, default=None,
                       help="Evaluations per trial, the pruner's steps (default: one every 100 000 steps, at least 2)")
    group.add_argument("--optimization-metric", type=str, default="reward", choices=METRICS,
                       help=f"Value of a trial: mean evaluation reward, or mission completion rate (success rate; "
                            f"needs --eval-episodes >= {MIN_MCR_EPISODES} to prune on)")
    group.add_argument("--grid", type=str, nargs="+", default=None, metavar="KEY=V1,V2",
                       help="Search space of --sampler grid, e.g. learning_rate=1e-4,3e-4 net_arch=small,big")
    group.add_argument("--storage", type=str, default=None, help=STORAGE_HELP)
    group.add_argument("--study-name", type=str, default=None,
                       help="Study to create or continue (default <algo>_<env>); the same name on every worker")
    group.add_argument("--trial-id", type=int, default=None,
                       help="Without -optimize: train with the hyperparameters of this trial of --study-name")
    group.add_argument("--optimization-log-path", type=str, default=None,
                       help="Folder for each trial's evaluations and best model (trial_<n>/)")
    group.add_argument("--no-optim-plots", action="store_true", default=False, help="Do not draw the study's plots")
    group.add_argument("--heartbeat-interval", type=int, default=60,
                       help="Seconds between a running trial's heartbeats")
    group.add_argument("--heartbeat-grace-period", type=int, default=None,
                       help="Seconds without heartbeat after which a trial of a dead worker is FAIL and re-queued "
                            "(default: twice the interval)")
    group.add_argument("--failed-trial-max-retry", type=int, default=3, help="Re-queues of a stale trial")


@dataclass
class OptunaConfig:
    """The search flags, checked (see :func:`add_optuna_arguments`)."""

    n_trials: int = 500
    max_total_trials: int | None = None
    n_jobs: int = 1
    sampler: str = "tpe"
    pruner: str = "median"
    n_startup_trials: int = 10
    n_evaluations: int | None = None
    optimization_metric: str = "reward"
    grid: list[str] | None = None
    storage: str | None = None
    study_name: str | None = None
    optimization_log_path: str | None = None
    no_optim_plots: bool = False
    heartbeat_interval: int = 60
    heartbeat_grace_period: int | None = None
    failed_trial_max_retry: int | None = 3

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> OptunaConfig:
        return cls(**{name: getattr(args, name) for name in cls.__dataclass_fields__})


def check_metric(metric: str, pruner: str, n_eval_episodes: int) -> None:
    """
    A success rate over a handful of episodes takes few values (0, 20, 40 % ...), so the median rule would
    prune on noise: refuse pruning on MCR below :data:`MIN_MCR_EPISODES` episodes, warn without pruning.
    """
    if metric != "mcr" or n_eval_episodes >= MIN_MCR_EPISODES:
        return
    message = (f"--optimization-metric mcr with --eval-episodes {n_eval_episodes}: a success rate over fewer than "
               f"{MIN_MCR_EPISODES} episodes is too coarse to rank trials")  # fmt: skip
    if pruner != "none":
        raise ValueError(f"{message}; pass --eval-episodes {MIN_MCR_EPISODES} or more, or --pruner none.")
    warnings.warn(message + ".", stacklevel=2)


# ------------------------------------------------------------------------------------------- zoo glue
@dataclass
class ZooTask:
    """
    The zoo's view of one algo on one env, resolved from ``train.py``'s flags.

    :param algo: the algo
    :param env_id: the env id
    :param base: its resolved hyperparameters, ``policy_kwargs`` as a dict, zoo keys (``n_timesteps``...) kept
    :param n_timesteps: environment steps per trial
    :param n_envs: training env copies
    :param device: the torch device
    """

    algo: str
    env_id: str
    base: dict[str, Any]
    n_timesteps: int
    n_envs: int = 1
    device: str = "auto"

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ZooTask:
        """Resolve ``--algo --env -n -params --env-kwargs -conf --n-envs --device`` as ``train.py`` does."""

        hyperparams, source = resolve_hyperparams(args.algo, args.env, args.conf_file, args.hyperparams,
                                                        args.env_kwargs)  # fmt: skip
        if args.n_envs is not None:
            hyperparams["n_envs"] = args.n_envs
        n_timesteps = args.n_timesteps if args.n_timesteps > 0 else int(hyperparams.get("n_timesteps", 0))
        if n_timesteps <= 0:
            raise ValueError(f"No n_timesteps in {source}; pass -n.")
        if "policy_kwargs" in hyperparams:
            # Sampled network settings are merged into the YAML's, so they must be a dict here.
            hyperparams["policy_kwargs"] = parse_kwargs("policy_kwargs", hyperparams["policy_kwargs"])
        return cls(args.algo, args.env, hyperparams, n_timesteps, int(hyperparams.get("n_envs", 1)), args.device)

    def check(self, hyperparams: dict[str, Any], source: str) -> None:
        """Fail now, not in every trial, on keys the algo does not take (``check_hyperparams``)."""
        check_hyperparams(self.algo, {k: v for k, v in hyperparams.items() if k != "policy_kwargs"}, source)

    def builder(self) -> ModelBuilder:
        """``(hyperparams, seed) -> TrialModel`` through ``create_model`` and the zoo's envs."""
        spec = registry.get_algo(self.algo)
        env_fn = registry.make_env_fn(self.env_id, self.base.get("env_kwargs") or {})

        def build(hyperparams: dict[str, Any], seed: int | None) -> TrialModel:
            env = registry.make_vec_env_for(spec, env_fn, self.n_envs, seed=seed)
            eval_env = registry.make_vec_env_for(spec, env_fn, 1, seed=runs.VALIDATION_SEED)
            model = create_model(self.algo, env, hyperparams, seed, self.device, None, verbose=0)
            return TrialModel(model, eval_env, registry.agents_per_step(spec, env))

        return build


def open_study(config: OptunaConfig, study_name: str, settings: dict[str, Any], log_folder: str,
               sampler: BaseSampler, pruner: BasePruner) -> optuna.Study:  # fmt: skip
    """Create or continue ``study_name`` in the configured storage, refusing one made with other settings."""
    storage = make_storage(config.storage, log_folder, config.heartbeat_interval, config.heartbeat_grace_period,
                           config.failed_trial_max_retry)  # fmt: skip
    study = optuna.create_study(storage=storage, study_name=study_name, sampler=sampler, pruner=pruner,
                                direction="maximize", load_if_exists=True)  # fmt: skip
    check_study_settings(study, settings)
    if "command" not in study.user_attrs:
        study.set_user_attr("command", command_line())
    return study


def hyperparameters_optimization(args: argparse.Namespace) -> optuna.Study:
    """
    ``train.py -optimize``: create or continue the study, run this worker's trials, write the report under
    ``<log folder>/<algo>/optuna_<study>/``.

    :param args: ``train.py``'s parsed command line
    :return: the study
    """
    config = OptunaConfig.from_args(args)
    if getattr(args, "trained_agent", ""):
        raise ValueError("-optimize builds every trial's model from scratch; it does not go with -i/--trained-agent.")
    set_num_threads(getattr(args, "num_threads", 1))
    task = ZooTask.from_args(args)
    n_evaluations = config.n_evaluations if config.n_evaluations is not None else max(2, task.n_timesteps // 100_000)
    if n_evaluations < 1 or task.n_timesteps < n_evaluations:
        raise ValueError(f"--n-evaluations must lie in [1, n_timesteps={task.n_timesteps}], got {n_evaluations}.")
    if config.n_startup_trials < 0:
        raise ValueError(f"--n-startup-trials must be >= 0, got {config.n_startup_trials}.")
    if args.trial_id is not None:
        raise ValueError("--trial-id trains one trial's hyperparameters; it does not go with -optimize.")
    check_metric(config.optimization_metric, config.pruner, args.eval_episodes)
    grid = parse_grid(config.grid)
    if grid and config.sampler != "grid":
        raise ValueError("--grid is the search space of --sampler grid; pass --sampler grid with it.")
    if grid:
        task.check(hyperparams_opt.apply_overrides({}, {k: v[0] for k, v in grid.items()}), "--grid")
    seed = args.seed if args.seed >= 0 else None
    study_name = config.study_name or f"{args.algo}_{registry.env_name(args.env)}"
    settings = {"algo": args.algo, "env": args.env, "n_timesteps": task.n_timesteps,
                "metric": config.optimization_metric, "n_eval_episodes": args.eval_episodes,
                "n_evaluations": n_evaluations, "sampler": config.sampler, "grid": grid}  # fmt: skip
    study = open_study(config, study_name, settings, args.log_folder,
                       make_sampler(config.sampler, seed, config.n_startup_trials, grid),
                       make_pruner(config.pruner, config.n_startup_trials, n_evaluations))  # fmt: skip
    if args.verbose:
        url = storage_url(config.storage, args.log_folder)
        print(f"Study {study_name!r} in {redact_credentials(url)}: {len(study.trials)} trials so far; "
              f"sampler {config.sampler}, pruner {config.pruner}, {n_evaluations} evaluations of "
              f"{args.eval_episodes} episodes per trial.", flush=True)  # fmt: skip
    objective = Objective(sampled_setup(args.algo, task.base, seed, grid), task.builder(), task.n_timesteps,
                          n_evaluations, args.eval_episodes, config.optimization_metric,
                          config.optimization_log_path, args.verbose)  # fmt: skip
    interrupted = run_study(study, objective, config.n_trials, config.max_total_trials, config.n_jobs)
    folder = os.path.join(args.log_folder, args.algo, f"optuna_{study_name}")
    report = write_report(study, folder, f"Hyperparameter search: {args.algo} on {args.env}",
                          plots=not config.no_optim_plots)  # fmt: skip
    if args.verbose:
        counts = ", ".join(f"{n} {s}" for s, n in sorted(state_counts(study).items()))
        print(f"Trials: {counts}. Report: {report}", flush=True)
    if interrupted:  # after the report of the finished trials: train.py exits with 130
        raise KeyboardInterrupt
    return study


def load_trial_hyperparams(args: argparse.Namespace, base: dict[str, Any]) -> dict[str, Any]:
    """
    ``--trial-id`` without ``-optimize``: ``base`` with the stored trial's params, converted by the same
    sampler (or grid) that made them.

    :param args: ``train.py``'s parsed command line (``--storage --study-name --trial-id --log-folder``)
    :param base: the resolved hyperparameters (``policy_kwargs`` a dict or the YAML's string)
    :return: the trial's hyperparameters
    """

    if "policy_kwargs" in base:
        base = {**base, "policy_kwargs": parse_kwargs("policy_kwargs", base["policy_kwargs"])}
    if args.study_name is None:
        raise ValueError("--trial-id needs --study-name (and --storage if the study is not in the log folder).")
    study = optuna.load_study(study_name=args.study_name, storage=storage_url(args.storage, args.log_folder))
    algo = study.user_attrs.get("settings", {}).get("algo")
    if algo is not None and algo != args.algo:
        raise ValueError(f"Study {args.study_name!r} searched algo {algo!r}, not --algo {args.algo!r}.")
    matches = [t for t in study.get_trials(deepcopy=False) if t.number == args.trial_id]
    if not matches:
        raise ValueError(f"Study {args.study_name!r} has no trial {args.trial_id} (it has {len(study.trials)}).")
    params = matches[0].params
    if study.user_attrs.get("settings", {}).get("sampler") == "grid":
        return hyperparams_opt.apply_overrides(base, params)
    return hyperparams_opt.merge_hyperparams(base, hyperparams_opt.hyperparams_of_params(args.algo, params))
