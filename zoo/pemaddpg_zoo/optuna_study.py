"""Running an Optuna study: the names of ``--sampler`` and ``--pruner`` (rl_zoo3's factories, plus QMC and grid:
:meth:`pemaddpg_zoo.experiment.ZooExperimentManager._create_sampler`), this worker's trials with rl-zoo's
``--n-trials`` / ``--max-total-trials`` semantics, the settings a study is tied to, and its report
(``trials.csv``: Optuna's ``trials_dataframe``; ``best_hyperparams.yml``, Optuna's plots, ``report.md``). Optuna
is the scheduler: every worker process (on one machine or many) runs ``study.optimize`` on one shared storage.
"""

from __future__ import annotations

import os
import warnings
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

import optuna
import yaml
from optuna.pruners import BasePruner
from optuna.samplers import BaseSampler
from optuna.study import MaxTrialsCallback
from optuna.trial import FrozenTrial, TrialState

from pemaddpg_zoo.commandline import command_line, redact_credentials
from pemaddpg_zoo.optuna_storage import StorageSettings

SAMPLERS = ("tpe", "random", "qmc", "grid")


PRUNERS = ("median", "halving", "none")


#: Trial states that count towards ``--max-total-trials`` (running ones too, as rl-zoo does, so that
#: workers do not overshoot by one trial each).
COUNTED_STATES = (TrialState.COMPLETE, TrialState.RUNNING, TrialState.PRUNED)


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
        raise ValueError(
            f"Study {study.study_name!r} was made with other settings ({details}). "
            "Use another --study-name or the same settings."
        )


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
        study.optimize(
            objective, n_trials=n_trials, n_jobs=n_jobs, catch=(Exception,), callbacks=callbacks, gc_after_trial=True
        )
    except KeyboardInterrupt:
        print("Interrupted: the trial in progress is lost, the finished ones are in the storage.")
        return True
    return False


def state_counts(study: optuna.Study) -> dict[str, int]:
    """How many trials are in each state."""
    return dict(Counter(t.state.name for t in study.get_trials(deepcopy=False)))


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
    # One row per trial (Optuna's table): its number, value, times, state, params and user attributes but the
    # full hyperparameters, which best_hyperparams.yml holds for the best trial.
    trials = study.trials_dataframe().drop(columns="user_attrs_hyperparams", errors="ignore")
    trials.to_csv(os.path.join(folder, "trials.csv"), index=False)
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


def open_study(
    storage: StorageSettings,
    log_folder: str,
    study_name: str,
    settings: dict[str, Any],
    sampler: BaseSampler,
    pruner: BasePruner,
) -> optuna.Study:
    """
    Create or continue ``study_name`` in ``storage`` (default: the SQLite file in ``log_folder``), refusing one
    made with other settings.

    :param storage: the storage and its heartbeats
    :param log_folder: the log folder
    :param study_name: the study's name
    :param settings: the study's fixed settings (recorded; a continued study must have the same)
    :param sampler: its sampler
    :param pruner: its pruner
    """
    study = optuna.create_study(
        storage=storage.make(log_folder),
        study_name=study_name,
        sampler=sampler,
        pruner=pruner,
        direction="maximize",
        load_if_exists=True,
    )
    check_study_settings(study, settings)
    if "command" not in study.user_attrs:
        study.set_user_attr("command", command_line())
    return study
