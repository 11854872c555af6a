"""Sensitivity of PE-MADDPG to its hyperparameters (the paper's section 5.2), as Optuna studies.

rl_zoo3's search samples every hyperparameter at once; a one-at-a-time grid over seeds is not one of its
modes.

One-at-a-time: each parameter moves over a few values while the others keep their defaults (the YAML's
entry), several seeds per value. Every (point, seed) is a trial of ONE study with Optuna's ``GridSampler``
over a categorical ``point`` ("default", "learning_rate=0.0003", ...) times ``seed``, no pruner, so the
work spreads over any number of workers (same ``--storage`` and ``--study-name``) and a rerun resumes it.
Workers can draw the same grid cell at once; such duplicates are merged (the first finished one counts,
and a worker that finds the cell already done returns its value without training).

One-at-a-time data cannot say which parameter matters most, so ``--importance-trials N`` adds a separate
study that samples all parameters at once (QMC or random) and ranks them with fANOVA.

    python zoo/paper/sensitivity.py --algo pemaddpg --env urban_inspection_v2 -n 10000 --seeds 0 1 \\
        --output logs/sensitivity_v2 --importance-trials 16
    python zoo/paper/sensitivity.py ... --report-only      # tables, plots and report from the stored trials
"""

from __future__ import annotations

import argparse
import ast
import math
import os
import shlex
import sys
from collections.abc import Callable, Sequence
from typing import Any

import optuna
from optuna.pruners import NopPruner
from optuna.samplers import GridSampler, QMCSampler, RandomSampler
from optuna.trial import TrialState

import sensitivity_results
from pemaddpg_zoo import (
    commandline,
    hyperparams_opt,
    optimize,
    optuna_objective,
    optuna_storage,
    optuna_study,
    registry,
)
from pemaddpg_zoo.commandline import EXIT_INTERRUPTED, stop_on_sigterm
from pemaddpg_zoo.hyperparams import StoreDict

#: The paper's sensitivity parameters and default grids around the urban task's settings (each grid holds
#: the default: it is the shared "default" point). Initial noise 0.2 lies inside every pair of bounds here.
DEFAULT_GRIDS: dict[str, list[float]] = {
    "noise_sigma": [0.1, 0.2, 0.3],
    "noise_sigma_step": [0.01, 0.02, 0.05],
    "noise_sigma_min": [0.01, 0.02, 0.05],
    "noise_sigma_max": [0.35, 0.5, 0.8],
    "learning_rate": [3e-5, 1e-4, 3e-4],
    "critic_learning_rate": [6e-5, 2e-4, 6e-4],
    "batch_size": [64, 128, 256],
    "tau": [0.002, 0.005, 0.01],
    "gamma": [0.9, 0.95, 0.99],
}
#: Parameters sampled as integers in the importance study.
INTEGER = {"batch_size"}


# ------------------------------------------------------------------------------------------------ grid


def check_noise(hyperparams: dict[str, Any], where: str) -> None:
    """The adaptive noise needs ``noise_sigma_min < noise_sigma < noise_sigma_max``."""
    low, sigma, high = (hyperparams.get(k) for k in ("noise_sigma_min", "noise_sigma", "noise_sigma_max"))
    if None not in (low, sigma, high) and not low < sigma < high:
        raise ValueError(f"{where}: noise_sigma_min < noise_sigma < noise_sigma_max fails ({low}, {sigma}, {high}).")


def build_points(base: dict[str, Any], grids: dict[str, Sequence[Any]]) -> list[str]:
    """
    The grid's points: ``"default"`` (the YAML's values) then every non-default value of every parameter.
    Each grid must contain the parameter's default, so that every parameter's curve passes through the
    shared default point.

    :param base: the resolved hyperparameters
    :param grids: parameter -> values
    :return: the point names
    """
    points = [sensitivity_results.DEFAULT_POINT]
    for param, values in grids.items():
        if param not in base:
            raise ValueError(f"Sensitivity parameter {param!r} has no default in the hyperparameters; set it there.")
        if not any(_same(value, base[param]) for value in values):
            raise ValueError(f"The grid of {param} {list(values)} must contain its default {base[param]!r}.")
        for value in values:
            if _same(value, base[param]):
                continue
            check_noise({**base, param: value}, f"{param}={value}")
            points.append(sensitivity_results.point_name(param, value))
    if len(set(points)) != len(points):
        raise ValueError(f"A sensitivity grid repeats a value: {points}.")
    return points


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=1e-9)
    return a == b


def parse_values(items: Sequence[str] | None) -> dict[str, list[Any]]:
    """``--values learning_rate=1e-4,3e-4,1e-3`` -> ``{"learning_rate": [...]}`` (numbers only)."""
    grids: dict[str, list[Any]] = {}
    for item in items or []:
        param, sep, values = item.partition("=")
        if not sep or not values:
            raise ValueError(f"Malformed --values entry {item!r}: expected PARAM=V1,V2,...")
        try:
            grids[param] = [ast.literal_eval(v.strip()) for v in values.split(",")]
        except (ValueError, SyntaxError) as error:
            raise ValueError(f"--values {item!r}: {error}") from None
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in grids[param]):
            raise ValueError(f"--values {item!r}: the values must be numbers.")
    return grids


# ------------------------------------------------------------------------------------------ importance
def importance_setup(base: dict[str, Any], grids: dict[str, Sequence[float]], seed: int) -> optuna_objective.TrialSetup:
    """
    Trials of the importance study: every parameter sampled at once over its grid's range (log scale where
    :data:`LOG_SCALE` says so), the others at their defaults; trial ``n`` trains with seed ``seed + n``.
    """
    ranges = {param: (min(values), max(values)) for param, values in grids.items()}
    noise = [ranges.get(k) for k in ("noise_sigma_min", "noise_sigma", "noise_sigma_max")]
    if None not in noise and not (noise[0][1] < noise[1][0] and noise[1][1] < noise[2][0]):  # type: ignore[index]
        raise ValueError(
            f"The ranges of noise_sigma_min, noise_sigma, noise_sigma_max overlap ({noise}): a joint "
            "sample could break noise_sigma_min < noise_sigma < noise_sigma_max."
        )

    def setup(trial: optuna.Trial) -> tuple[dict[str, Any], int]:
        overrides: dict[str, Any] = {}
        for param, (low, high) in ranges.items():
            if param in INTEGER:
                log = param in sensitivity_results.LOG_SCALE
                overrides[param] = trial.suggest_int(param, int(low), int(high), log=log)
            else:
                overrides[param] = trial.suggest_float(param, low, high, log=param in sensitivity_results.LOG_SCALE)
        return hyperparams_opt.apply_overrides(base, overrides), seed + trial.number

    return setup


# ---------------------------------------------------------------------------------------------- report


# ------------------------------------------------------------------------------------------------- CLI
def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", type=str, default="pemaddpg", help="the algo (its YAML entry gives the defaults)")
    parser.add_argument(
        "--env",
        type=str,
        default="urban_inspection_v2",
        help="env id or module:factory (default v2, the task that learns)",
    )
    parser.add_argument("-n", "--n-timesteps", type=int, default=10_000, help="environment steps per run")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="training seeds of every point")
    parser.add_argument(
        "--params",
        type=str,
        nargs="+",
        default=list(DEFAULT_GRIDS),
        choices=list(DEFAULT_GRIDS),
        metavar="PARAM",
        help=f"parameters to vary (default all: {', '.join(DEFAULT_GRIDS)})",
    )
    parser.add_argument(
        "--values",
        type=str,
        nargs="+",
        default=None,
        metavar="PARAM=V1,V2",
        help="replace a parameter's grid (must include its default)",
    )
    parser.add_argument("--eval-episodes", type=int, default=10, help="evaluation episodes at the end of each run")
    parser.add_argument(
        "--metric", type=str, default="reward", choices=optuna_objective.METRICS, help="the result of a run"
    )
    parser.add_argument(
        "--output", type=str, default="logs/sensitivity", help="report, table and figures (default logs/sensitivity)"
    )
    parser.add_argument("-f", "--log-folder", type=str, default="logs", help="where the default SQLite study lives")
    optuna_storage.add_storage_arguments(parser)
    parser.add_argument("--study-name", type=str, default=None, help="default sensitivity_<algo>_<env>")
    parser.add_argument("--n-jobs", type=int, default=1, help="parallel trials (threads) in this process")
    parser.add_argument(
        "--importance-trials",
        type=int,
        default=0,
        help="trials of the separate all-at-once study for fANOVA importances (0: none)",
    )
    parser.add_argument("--importance-sampler", type=str, default="qmc", choices=["qmc", "random"])
    parser.add_argument("--report-only", action="store_true", help="write the report from the stored trials only")
    parser.add_argument(
        "-params",
        "--hyperparams",
        type=str,
        nargs="+",
        action=StoreDict,
        help="override the YAML's defaults, e.g. policy_kwargs:'dict(net_arch=[64, 64])'",
    )
    parser.add_argument("--env-kwargs", type=str, nargs="+", action=StoreDict, help="e.g. max_steps:200")
    parser.add_argument("-conf", "--conf-file", type=str, default=None, help="hyperparameter YAML")
    parser.add_argument("--device", type=str, default="cpu", help="torch device")
    commandline.add_num_threads_argument(parser)
    parser.add_argument("--verbose", type=int, default=1)
    return parser.parse_args(argv)


def requeue_failed(study: optuna.Study, points: Sequence[str], seeds: Sequence[int]) -> int:
    """
    ``GridSampler`` counts failed cells as visited; on a rerun, queue the cells that only ever failed so the
    study resumes them. Cells waiting, running or done are left alone.
    """
    trials = study.get_trials(deepcopy=False)
    live = {(t.params.get("point"), t.params.get("seed")) for t in trials if t.state != TrialState.FAIL}
    failed = {(t.params.get("point"), t.params.get("seed")) for t in trials if t.state == TrialState.FAIL}
    queued = 0
    for point in points:
        for seed in seeds:
            if (point, seed) in failed and (point, seed) not in live:
                study.enqueue_trial({"point": point, "seed": seed})
                queued += 1
    return queued


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    commandline.set_num_threads(args.num_threads)
    task = optimize.ZooTask.resolve(
        args.algo, args.env, args.conf_file, args.hyperparams, args.env_kwargs, args.n_timesteps, device=args.device
    )
    grids = {param: DEFAULT_GRIDS[param] for param in args.params}
    for param, values in parse_values(args.values).items():
        if param not in grids:
            raise ValueError(f"--values {param}: not among --params {args.params}.")
        grids[param] = values
    task.check({param: values[0] for param, values in grids.items()}, "the sensitivity parameters")
    check_noise(task.base, "the defaults")
    points = build_points(task.base, grids)
    seeds = list(dict.fromkeys(args.seeds))
    if len(seeds) < 1 or args.eval_episodes < 1:
        raise ValueError("Pass at least one seed and one evaluation episode.")
    if args.metric == "mcr" and args.eval_episodes < optuna_objective.MIN_MCR_EPISODES:
        optuna_objective.check_metric("mcr", "none", args.eval_episodes)  # a warning: no pruning here
    name = args.study_name or f"sensitivity_{args.algo}_{registry.env_name(args.env)}"
    settings = {
        "algo": args.algo,
        "env": args.env,
        "n_timesteps": task.n_timesteps,
        "metric": args.metric,
        "n_eval_episodes": args.eval_episodes,
        "points": points,
        "seeds": seeds,
        "env_kwargs": task.base.get("env_kwargs") or {},
    }
    storage = optuna_storage.StorageSettings.from_args(args)
    study = optuna_study.open_study(
        storage, args.log_folder, name, settings, GridSampler({"point": points, "seed": seeds}, seed=0), NopPruner()
    )
    build = task.builder()
    interrupted = False
    if not args.report_only:
        queued = requeue_failed(study, points, seeds)
        if args.verbose and queued:
            print(f"Re-queued {queued} failed grid cell(s).")
        objective = optuna_objective.Objective(
            _grid_setup(task.base, points, seeds),
            build,
            task.n_timesteps,
            1,
            args.eval_episodes,
            args.metric,
            verbose=args.verbose,
        )
        sampler: GridSampler = study.sampler  # type: ignore[assignment]
        if not sampler.is_exhausted(study) or queued:
            n_trials = len(points) * len(seeds) + queued
            interrupted = optuna_study.run_study(
                study, _merging(study, objective, points, seeds), n_trials=n_trials, n_jobs=args.n_jobs
            )

    importances, n_importance = None, 0
    if args.importance_trials:
        if args.importance_trials < 2:
            raise ValueError("--importance-trials must be 0 or >= 2 (fANOVA needs several complete trials).")
        sampler_ = QMCSampler(seed=0, scramble=True) if args.importance_sampler == "qmc" else RandomSampler(seed=0)
        imp_settings = {**settings, "points": None, "sampler": args.importance_sampler, "grids": grids}
        imp_study = optuna_study.open_study(
            storage, args.log_folder, f"{name}_importance", imp_settings, sampler_, NopPruner()
        )
        if not args.report_only and not interrupted:
            objective = optuna_objective.Objective(
                importance_setup(task.base, grids, 1000 + min(seeds)),
                build,
                task.n_timesteps,
                1,
                args.eval_episodes,
                args.metric,
                verbose=args.verbose,
            )
            interrupted = optuna_study.run_study(
                imp_study, objective, max_total_trials=args.importance_trials, n_jobs=args.n_jobs
            )
        complete = imp_study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        n_importance = len(complete)
        if n_importance >= 2:
            os.makedirs(args.output, exist_ok=True)
            importances = sensitivity_results.write_importances(imp_study, args.output)

    os.makedirs(args.output, exist_ok=True)
    cells = sensitivity_results.merge_trials(study.get_trials(deepcopy=False))
    rows = sensitivity_results.parameter_table(cells, task.base, list(grids))
    sensitivity_results.write_table(rows, os.path.join(args.output, "table.csv"))
    metric_label = "mean evaluation reward" if args.metric == "reward" else "MCR (%)"
    for param in grids:
        sensitivity_results.plot_parameter(rows, param, metric_label, os.path.join(args.output, f"{param}.png"))
    missing = [(p, s) for p in points for s in seeds if (p, s) not in cells]
    given = [a for a in (sys.argv[1:] if argv is None else argv) if a != "--report-only"]
    settings["command"] = commandline.redact_credentials("python zoo/paper/sensitivity.py " + shlex.join(given))
    report = sensitivity_results.write_report(
        args.output,
        rows,
        list(grids),
        settings,
        cells,
        optuna_study.state_counts(study),
        missing,
        importances,
        n_importance,
    )
    if args.verbose:
        print(f"Report: {report} ({len(cells)} of {len(points) * len(seeds)} cells done)")
    if interrupted:  # after the report of the cells done: the script exits with 130
        raise KeyboardInterrupt
    return {"study": study, "rows": rows, "cells": cells, "missing": missing, "importances": importances}


def _suggest_cell(trial: optuna.Trial, points: Sequence[str], seeds: Sequence[int]) -> tuple[str, int]:
    # The GridSampler (or an enqueued trial) supplies the values; the choices must be the grid's own.
    return str(trial.suggest_categorical("point", list(points))), int(trial.suggest_categorical("seed", list(seeds)))


def _grid_setup(base: dict[str, Any], points: Sequence[str], seeds: Sequence[int]) -> optuna_objective.TrialSetup:
    def setup(trial: optuna.Trial) -> tuple[dict[str, Any], int]:
        point, seed = _suggest_cell(trial, points, seeds)
        return hyperparams_opt.apply_overrides(base, sensitivity_results.parse_point(point)), seed

    return setup


def _merging(
    study: optuna.Study, objective: optuna_objective.Objective, points: Sequence[str], seeds: Sequence[int]
) -> Callable[[optuna.Trial], float]:
    """The objective, short-circuited when another worker already finished the same (point, seed)."""

    def run(trial: optuna.Trial) -> float:
        cell = _suggest_cell(trial, points, seeds)
        for done in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
            if (done.params.get("point"), done.params.get("seed")) == cell:
                trial.set_user_attr("duplicate_of", done.number)
                return float(done.value)  # type: ignore[arg-type]
        return objective(trial)

    return run


def cli() -> int:
    """``python zoo/paper/sensitivity.py``: an interrupt (Ctrl-C, SIGTERM) exits with 130 after the report."""
    stop_on_sigterm()
    try:
        main()
    except KeyboardInterrupt:
        print("Interrupted: rerun the same command to continue the grid.", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


if __name__ == "__main__":
    sys.exit(cli())
