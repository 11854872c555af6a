"""Run the paper's comparisons (sections 5.1, 5.3, 5.4, 5.6) as a resumable grid and report them.

rl_zoo3 runs one experiment per command; the grid of runs over algorithms, seeds and settings is
``study_grid.py``, the report ``report.py``.

Usage::

    # DDPG / MAPPO / MADDPG / PE-MADDPG x 3 seeds, plus the scripted planner, on task v2 (--env: another task)
    python zoo/paper/compare.py --scripted -n 30000 --n-jobs 2 --output-dir logs/my_study
    # ... plus the ablation variants and the scalability study (2, 4, 6, 8 followers)
    python zoo/paper/compare.py --ablation --scripted -n 30000 --n-jobs 2 --output-dir logs/my_study \
        --scalability 2 4 6 8
    # the same runs' best validation models (best_model.zip), reported in logs/my_study/best_model/
    python zoo/paper/compare.py --scripted -n 30000 --n-jobs 2 --output-dir logs/my_study --load-best
    # the same runs' snapshots at their best validation MCR (trained with a snapshot at every evaluation),
    # reported in logs/my_study/selected_MCR/
    python zoo/paper/compare.py --scripted -n 30000 --n-jobs 2 --output-dir logs/my_study --select-checkpoint MCR
    # rebuild the tables and figures from what exists (same arguments, nothing is run)
    python zoo/paper/compare.py --ablation --scripted -n 30000 --output-dir logs/my_study \
        --scalability 2 4 6 8 --report-only
    # results/short_budget was made on task v0, before --env: its command with --env urban_inspection_v0

Every run is ``train.py`` then ``evaluate.py`` in its own subprocess with one torch thread, under
``<output-dir>/runs/<setting>/<algo>/seed_<seed>/`` (``setting`` is ``base`` or ``n_followers_<k>``).
A run counts as complete when its ``training_complete.json`` and its ``eval/eval_metrics.json`` (``eval_best/``
with ``--load-best``, ``eval_select_<metric>/`` with ``--select-checkpoint``) exist; complete runs are skipped,
so rerunning the same command resumes an interrupted study. A run that trained but was not evaluated is only
evaluated; a partial training run with a checkpoint (``train.py --checkpoint-freq``, on by default for the
off-policy algorithms, and written on Ctrl-C) goes on from its
latest checkpoint in its own folder (``train.py --resume``); one without is deleted and trained again.
A failed run is reported and left out of the tables; the others go on. Tables and figures are
written by :mod:`report`.

Ctrl-C (SIGINT) or SIGTERM cancels the queued runs and stops the live ones (each run is in its own process
group, so this process forwards one SIGTERM to it: ``train.py`` saves its model and exits), then exits with
status 130 without a report; the same command resumes the study (interrupted runs go on from their
checkpoints).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import study_grid
from pemaddpg_zoo.commandline import EXIT_INTERRUPTED, stop_on_sigterm
from pemaddpg_zoo.registry import ENVS
from pemaddpg_zoo.seeds import DEFAULT_EVALUATION_SPLIT, EVALUATION_SPLITS
from pemaddpg_zoo.snapshots import SELECTION_METRICS
from report import write_report
from study_results import BASELINE, Budget, EvaluatedModel, RunResult, Study, display_name, load_run

#: The comparison table's algorithms (paper section 5.3).
MAIN_ALGOS = ("ddpg", "mappo", BASELINE, "pemaddpg")
#: Algorithms ``train.py`` trains.
LEARNED_ALGOS = ("ddpg", "mappo", "maddpg", "pemaddpg", "maddpg_per", "maddpg_noise", "maddpg_attention")
#: Algorithms ``train.py --warm-start`` can warm-start (those with ``warm_start``: PE-MADDPG and MADDPG).
WARM_STARTABLE = ("maddpg", "pemaddpg", "maddpg_per", "maddpg_noise", "maddpg_attention")


def collect(grid: study_grid.Grid, args: argparse.Namespace) -> Study:
    """Load every complete run into a :class:`~study_results.Study`; incomplete ones are listed as missing.

    :param grid: the study's runs.
    :param args: parsed command line.
    """
    loaded: dict[study_grid.Job, RunResult] = {}
    missing: list[str] = []
    for job in grid.jobs:
        if not job.is_complete():
            missing.append(f"{job.describe()}: no result")
            continue
        try:
            loaded[job] = load_run(job.eval_dir / study_grid.EVAL_FILE, job.run_dir(), job.seed)
        except (OSError, ValueError, KeyError) as err:
            missing.append(f"{job.describe()}: unreadable ({err})")

    def results(group: dict[str, tuple[study_grid.Job, ...]]) -> dict[str, list[RunResult]]:
        return {algo: [loaded[j] for j in jobs if j in loaded] for algo, jobs in group.items()}

    budget = Budget(
        n_timesteps=args.n_timesteps,
        seeds=tuple(args.seeds),
        eval_episodes=args.eval_episodes,
        scalability_seeds=tuple(args.scalability_seeds) if args.scalability else (),
        env_kwargs=tuple(args.env_kwargs),
        hyperparams=tuple(args.hyperparams),
        model=args.evaluated_model,
    )
    return Study(
        budget=budget,
        main=results(grid.main),
        ablation=results(grid.ablation) if grid.ablation else None,
        scalability={n: results(g) for n, g in grid.scalability.items()} if grid.scalability else None,
        missing=missing,
    )


def _positive(kind: type) -> Callable[[str], int | float]:
    def parse(text: str) -> int | float:
        value = kind(text)
        if value <= 0:
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return value

    return parse


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse and check the command line (bad input fails here, before anything runs).

    :param argv: arguments (default: ``sys.argv[1:]``).
    """
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--algos", nargs="+", default=list(MAIN_ALGOS), help="algorithms of the comparison table")
    parser.add_argument("--ablation", action="store_true", help="also train the ablation variants; ablation table")
    parser.add_argument("--scripted", action="store_true", help="also evaluate the scripted planner")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2], help="training seeds")
    parser.add_argument("-n", "--n-timesteps", type=_positive(int), default=30_000, help="env steps per training run")
    parser.add_argument("--n-jobs", type=_positive(int), default=1, help="runs at a time (one torch thread each)")
    parser.add_argument(
        "--output-dir", default="logs/compare", help="where runs, tables and figures go (default logs/compare)"
    )
    parser.add_argument(
        "--env",
        default=study_grid.ENV_ID,
        choices=list(ENVS),
        help=f"the task of every run (default {study_grid.ENV_ID})",
    )
    parser.add_argument(
        "--warm-start",
        default="",
        choices=["", "planner"],
        help="passed to train.py: warm-start every learned run from the scripted planner (PE-MADDPG "
        "and the MADDPG variants only)",
    )
    parser.add_argument("--env-kwargs", nargs="+", default=[], metavar="KEY:VALUE", help="env settings of every run")
    parser.add_argument(
        "-params", "--hyperparams", nargs="+", default=[], metavar="KEY:VALUE", help="hyperparameters of every run"
    )
    parser.add_argument("--eval-episodes", type=_positive(int), default=100, help="evaluation episodes per run")
    parser.add_argument(
        "--train-eval-freq", type=int, default=None, help="passed to train.py as --eval-freq (default: its own)"
    )
    parser.add_argument(
        "--train-eval-episodes",
        type=_positive(int),
        default=None,
        help="passed to train.py as --eval-episodes (default: its own); the tables use --eval-episodes",
    )
    parser.add_argument("--scalability", nargs="+", type=_positive(int), default=[], metavar="N_FOLLOWERS")
    parser.add_argument("--scalability-algos", nargs="+", default=[BASELINE, "pemaddpg"])
    parser.add_argument("--scalability-seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--run-timeout", type=_positive(float), default=None, help="seconds before a run is killed")
    parser.add_argument(
        "--num-threads",
        type=int,
        default=1,
        help="torch threads of each run, passed to train.py and evaluate.py (default 1; see there)",
    )
    parser.add_argument(
        "--load-best",
        action="store_true",
        help="evaluate each trained run's best validation model (best_model.zip) instead of its final model: the\n"
        "evaluations go to eval_best/ beside eval/, the report to <output-dir>/best_model/ (training is shared,\n"
        "so a study can report both); needs evaluations during training (--train-eval-freq > 0)",
    )
    parser.add_argument(
        "--select-checkpoint",
        default=None,
        choices=SELECTION_METRICS,
        metavar="METRIC",
        help="evaluate each trained run's snapshot at its best validation METRIC (evaluate.py --select-checkpoint;\n"
        f"one of {', '.join(SELECTION_METRICS)}) instead of its final model: runs train with a snapshot at every\n"
        "evaluation (train.py --save-freq), the evaluations go to eval_select_<METRIC>/ beside eval/, the\n"
        "report to <output-dir>/selected_<METRIC>/",
    )
    parser.add_argument(
        "--eval-split",
        default=DEFAULT_EVALUATION_SPLIT,
        choices=EVALUATION_SPLITS,
        help="the episode seeds of every evaluation (evaluate.py --split; default dev): test is the final test of a\n"
        "pre-registered study, each use logged; another split than dev goes to eval_<split>/ beside eval/ and\n"
        "the report to <output-dir>/<split>/",
    )
    parser.add_argument("--report-only", action="store_true", help="rebuild tables and figures; run nothing")
    args = parser.parse_args(argv)
    for option in ("algos", "scalability_algos"):
        unknown = [a for a in getattr(args, option) if a not in LEARNED_ALGOS]
        if unknown:
            parser.error(f"--{option.replace('_', '-')}: unknown algo(s) {unknown}; choose from {list(LEARNED_ALGOS)}")
    if args.warm_start:
        algos = [
            *args.algos,
            *(study_grid.ABLATION_ALGOS if args.ablation else ()),
            *(args.scalability_algos if args.scalability else ()),
        ]
        cannot = sorted(set(algos) - set(WARM_STARTABLE))
        if cannot:
            parser.error(f"--warm-start: {cannot} cannot warm-start; pass --algos among {list(WARM_STARTABLE)}")
    for option in ("algos", "seeds", "scalability", "scalability_algos", "scalability_seeds"):
        values = getattr(args, option)
        if len(set(values)) != len(values):
            parser.error(f"--{option.replace('_', '-')} has duplicates: {values}")
    try:
        for item in args.env_kwargs:
            study_grid.kwarg_key(item)
        for item in args.hyperparams:
            if ":" not in item:
                raise ValueError(f"-params items must be key:value, got {item!r}")
    except ValueError as err:
        parser.error(str(err))
    try:
        args.evaluated_model = EvaluatedModel.from_flags(args.load_best, args.select_checkpoint, args.eval_split)
    except ValueError as err:
        parser.error(str(err))
    for flag, given in (("--load-best", args.load_best), ("--select-checkpoint", args.select_checkpoint)):
        if given and args.train_eval_freq is not None and args.train_eval_freq <= 0:
            parser.error(f"{flag} needs evaluations during training: drop --train-eval-freq 0 (or {flag})")
    return args


def main(argv: Sequence[str] | None = None, runner: study_grid.Runner | None = None) -> int:
    """Run the study (unless ``--report-only``) and write its report.

    :param argv: command-line arguments.
    :param runner: command runner, for tests (default: subprocesses).
    :return: 0, 1 when a run failed, 130 when interrupted (Ctrl-C).
    """
    args = parse_args(argv)
    grid = study_grid.build_grid(args)
    study_grid.check_budgets(grid.jobs, args)
    untrained = [j for j in grid.jobs if j.trained and j.run_dir() is None]
    if args.eval_split == "test" and untrained and not args.report_only:
        # The test seeds are looked at once, at the end of a study: never while some of its runs could still change.
        raise SystemExit(
            f"--eval-split test: {len(untrained)} of the study's runs have not finished training (first: "
            f"{untrained[0].describe()}); finish them with the same command without --eval-split test"
        )
    failed: list[study_grid.Outcome] = []
    if not args.report_only:
        todo = sum(not j.is_complete() for j in grid.jobs)
        print(f"{len(grid.jobs)} runs, {len(grid.jobs) - todo} already complete, {args.n_jobs} at a time", flush=True)
        start = time.perf_counter()
        try:
            failed = [o for o in study_grid.run_grid(grid.jobs, args, runner) if o.status == "failed"]
        except KeyboardInterrupt:
            return EXIT_INTERRUPTED
        print(f"grid finished in {time.perf_counter() - start:.0f} s", flush=True)
    study = collect(grid, args)
    report_dir = Path(args.output_dir) / study.budget.model.report_subdir
    written = write_report(report_dir, study)
    print(f"report: {report_dir / 'report.md'} ({len(written)} files)")
    for outcome in failed:
        print(f"FAILED {outcome.job.describe()} ({display_name(outcome.job.algo)}): {outcome.message}", file=sys.stderr)
    return int(bool(failed))


def cli() -> int:
    """``python zoo/paper/compare.py``: a SIGTERM stops the comparison like a Ctrl-C; returns the exit status."""
    stop_on_sigterm()
    return main()


if __name__ == "__main__":
    sys.exit(cli())
