"""Run the paper's comparisons (sections 5.1, 5.3, 5.4, 5.6) as a resumable grid and report them.

Usage::

    # DDPG / MAPPO / MADDPG / PE-MADDPG x 3 seeds, plus the scripted planner
    python zoo/compare.py --scripted -n 30000 --n-jobs 2 --output-dir results/short_budget
    # ... plus the ablation variants and the scalability study (2, 4, 6, 8 followers)
    python zoo/compare.py --ablation --scripted -n 30000 --n-jobs 2 --output-dir results/short_budget \
        --scalability 2 4 6 8
    # rebuild the tables and figures from what exists (same arguments, nothing is run)
    python zoo/compare.py --ablation --scripted -n 30000 --output-dir results/short_budget \
        --scalability 2 4 6 8 --report-only

Every run is ``train.py`` then ``evaluate.py`` in its own subprocess with one torch thread, under
``<output-dir>/runs/<setting>/<algo>/seed_<seed>/`` (``setting`` is ``base`` or ``n_followers_<k>``).
A run counts as complete when its ``training_complete.json`` and its ``eval/eval_metrics.json`` exist;
complete runs are skipped, so rerunning the same command resumes an interrupted study. A run that
trained but was not evaluated is only evaluated; a partial training run with a checkpoint (``train.py
--checkpoint-freq``, on by default for the off-policy algorithms, and written on Ctrl-C) goes on from its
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
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from pemaddpg_zoo.commandline import EXIT_INTERRUPTED, stop_on_sigterm
from pemaddpg_zoo.report import write_report
from pemaddpg_zoo.study_results import BASELINE, Budget, RunResult, Study, display_name, load_run
from urban_uav import EnvConfig

ZOO_DIR = Path(__file__).resolve().parents[1]  # zoo/, the entry scripts
REPO_ROOT = ZOO_DIR.parent
ENV_ID = "urban_inspection_v0"
#: The comparison table's algorithms (paper section 5.3).
MAIN_ALGOS = ("ddpg", "mappo", BASELINE, "pemaddpg")
#: The ablation table's rows in the paper's order (section 5.6).
ABLATION_ALGOS = (BASELINE, "maddpg_noise", "maddpg_per", "maddpg_attention", "pemaddpg")
#: Algorithms ``train.py`` trains.
LEARNED_ALGOS = ("ddpg", "mappo", "maddpg", "pemaddpg", "maddpg_per", "maddpg_noise", "maddpg_attention")
#: Algorithms ``train.py --warm-start`` can warm-start (those with ``warm_start``: PE-MADDPG and MADDPG).
WARM_STARTABLE = ("maddpg", "pemaddpg", "maddpg_per", "maddpg_noise", "maddpg_attention")
SCRIPTED = "scripted"
EVAL_FILE = "eval_metrics.json"
DONE_FILE = "training_complete.json"
#: compare.py's own record of the budget a run was trained with.
BUDGET_FILE = "compare_budget.json"
#: A run folder's complete checkpoints (``train.CHECKPOINT_DIR`` and ``sb3_pemaddpg.common.checkpoints``' layout,
#: written here so that this module stays free of torch).
CHECKPOINT_GLOB = "checkpoints/checkpoint_*/progress.json"

#: Runs a command, writing its output to a log file; returns the exit status.
Runner = Callable[[Sequence[str], Path], int]


@dataclass(frozen=True)
class Job:
    """One run of the grid: train (unless scripted) and evaluate one algorithm on one setting.

    :param algo: ``--algo`` id or ``"scripted"``.
    :param seed: training seed (None for the scripted planner).
    :param setting: folder name of the env setting (``base`` or ``n_followers_<k>``).
    :param env_kwargs: ``key:value`` env settings of this run.
    :param root: the study's ``runs`` folder.
    :param env: the env id.
    """

    algo: str
    seed: int | None
    setting: str
    env_kwargs: tuple[str, ...]
    root: Path
    env: str = ENV_ID

    @property
    def log_folder(self) -> Path:
        """The ``-f`` folder of ``train.py`` (and ``evaluate.py`` for the scripted planner)."""
        leaf = self.log_root / self.algo
        return leaf if self.seed is None else leaf / f"seed_{self.seed}"

    @property
    def log_root(self) -> Path:
        return self.root / self.setting

    @property
    def eval_dir(self) -> Path:
        return self.log_folder / "eval"

    @property
    def trained(self) -> bool:
        return self.algo != SCRIPTED

    def run_dir(self) -> Path | None:
        """The newest run folder whose training finished normally, or None."""
        done = sorted((self.log_folder / self.algo).glob(f"{self.env}_*/{DONE_FILE}"), key=lambda p: _exp_id(p.parent))
        return done[-1].parent if done else None

    def resumable_run_dir(self) -> Path | None:
        """The newest unfinished run folder that has a checkpoint to go on from, or None."""
        runs = {p.parents[2] for p in (self.log_folder / self.algo).glob(f"{self.env}_*/{CHECKPOINT_GLOB}")}
        unfinished = sorted((r for r in runs if not (r / DONE_FILE).exists()), key=_exp_id)
        return unfinished[-1] if unfinished else None

    def is_complete(self) -> bool:
        """Trained (when it needs training) and evaluated."""
        return (self.eval_dir / EVAL_FILE).is_file() and (not self.trained or self.run_dir() is not None)

    def describe(self) -> str:
        seed = "" if self.seed is None else f" seed {self.seed}"
        return f"{self.algo}{seed} [{self.setting}]"


def _exp_id(run_dir: Path) -> int:
    suffix = run_dir.name.rsplit("_", 1)[-1]
    return int(suffix) if suffix.isdigit() else -1


def _kwarg_key(item: str) -> str:
    if ":" not in item:
        raise ValueError(f"--env-kwargs items must be key:value, got {item!r}")
    return item.split(":", 1)[0]


def _setting_kwargs(env_kwargs: Sequence[str], n_followers: int | None) -> tuple[str, tuple[str, ...]]:
    """Folder name and env kwargs of the base setting (None) or of a scalability setting.

    The scalability setting with the base setting's follower count is the base setting itself, so
    its runs are shared rather than trained twice.
    """
    base = {_kwarg_key(item): item for item in env_kwargs}
    base_followers = int(base["n_followers"].split(":", 1)[1]) if "n_followers" in base else EnvConfig.n_followers
    if n_followers is None or n_followers == base_followers:
        return "base", tuple(env_kwargs)
    kwargs = {**base, "n_followers": f"n_followers:{n_followers}"}
    return f"n_followers_{n_followers}", tuple(kwargs.values())


@dataclass(frozen=True)
class Grid:
    """The study's runs, and which of them each table uses."""

    jobs: tuple[Job, ...]
    main: dict[str, tuple[Job, ...]]
    ablation: dict[str, tuple[Job, ...]] | None
    scalability: dict[int, dict[str, tuple[Job, ...]]] | None


def build_grid(args: argparse.Namespace) -> Grid:
    """All jobs of the study, deduplicated (MADDPG and PE-MADDPG serve both tables, for example).

    :param args: parsed command line.
    """
    root = Path(args.output_dir).resolve() / "runs"
    jobs: dict[tuple, Job] = {}

    def job(algo: str, seed: int | None, n_followers: int | None = None) -> Job:
        setting, kwargs = _setting_kwargs(args.env_kwargs, n_followers)
        return jobs.setdefault((algo, seed, setting), Job(algo, seed, setting, kwargs, root, args.env))

    def group(algos: Sequence[str], seeds: Sequence[int], n_followers: int | None = None) -> dict:
        out = {algo: tuple(job(algo, s, n_followers) for s in seeds) for algo in algos}
        if args.scripted:
            out[SCRIPTED] = (job(SCRIPTED, None, n_followers),)
        return out

    main = group(args.algos, args.seeds)
    ablation = None
    if args.ablation:
        ablation = {a: tuple(job(a, s) for s in args.seeds) for a in ABLATION_ALGOS}
    scalability = None
    if args.scalability:
        scalability = {n: group(args.scalability_algos, args.scalability_seeds, n) for n in args.scalability}
    return Grid(tuple(jobs.values()), main, ablation, scalability)


def _train_command(job: Job, args: argparse.Namespace) -> list[str]:
    cmd = [sys.executable, str(ZOO_DIR / "train.py"), "--algo", job.algo, "--env", job.env]
    cmd += ["-n", str(args.n_timesteps), "--seed", str(job.seed), "-f", str(job.log_folder)]
    cmd += ["--num-threads", str(args.num_threads)]
    if job.env_kwargs:
        cmd += ["--env-kwargs", *job.env_kwargs]
    if args.hyperparams:
        cmd += ["-params", *args.hyperparams]
    if args.train_eval_freq is not None:
        cmd += ["--eval-freq", str(args.train_eval_freq)]
    if args.train_eval_episodes is not None:
        cmd += ["--eval-episodes", str(args.train_eval_episodes)]
    if args.warm_start:
        cmd += ["--warm-start", args.warm_start]
    return cmd


def _resume_command(run_dir: Path, args: argparse.Namespace) -> list[str]:
    # Its own settings and budget come from the run folder.
    return [sys.executable, str(ZOO_DIR / "train.py"), "--resume", str(run_dir), "--num-threads", str(args.num_threads)]


def _eval_command(job: Job, args: argparse.Namespace, run_dir: Path | None) -> list[str]:
    cmd = [sys.executable, str(ZOO_DIR / "evaluate.py"), "--algo", job.algo, "--env", job.env]
    cmd += ["--run-dir", str(run_dir)] if run_dir is not None else ["-f", str(job.log_folder)]
    cmd += ["-n", str(args.eval_episodes), "--output-dir", str(job.eval_dir), "--num-threads", str(args.num_threads)]
    if job.env_kwargs:
        cmd += ["--env-kwargs", *job.env_kwargs]
    return cmd


class Processes:
    """The grid's live subprocesses, so that an interrupt can stop them and no new one starts after it.

    Each run gets its own process group: a terminal's Ctrl-C then reaches this process only, which
    forwards exactly one SIGTERM to every run (a second signal could cut a model's save short). SIGTERM,
    not SIGINT: runs of a compare.py started in the background by a shell inherit SIGINT ignored, and
    train.py stops on SIGTERM exactly as on Ctrl-C.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._live: set[subprocess.Popen] = set()
        self.stopping = False

    def run(self, cmd: Sequence[str], log: Path, timeout: float | None = None) -> int:
        """Run ``cmd`` from the repository root with one BLAS/OpenMP thread, its output to ``log``.

        :return: the exit status (-9 when it ran past ``timeout``; 130 when interrupted or never started
            because the grid was interrupted).
        """
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
        log.parent.mkdir(parents=True, exist_ok=True)
        with open(log, "a") as f:
            with self._lock:
                if self.stopping:
                    return EXIT_INTERRUPTED
                f.write(f"$ {shlex.join(cmd)}\n")  # no credentials: the runs use no database
                f.flush()
                process = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=REPO_ROOT, env=env,
                                           process_group=0)  # fmt: skip
                self._live.add(process)
            try:
                return process.wait(timeout)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
                f.write(f"\n*** killed after {timeout} s\n")
                return -9
            finally:
                with self._lock:
                    self._live.discard(process)

    def interrupt(self) -> int:
        """Start no more runs and send SIGTERM to the live ones; returns how many were live."""
        with self._lock:
            self.stopping = True
            for process in self._live:
                process.send_signal(signal.SIGTERM)
            return len(self._live)


@dataclass(frozen=True)
class Outcome:
    """How one job went: ``skipped`` (already complete), ``done`` or ``failed``."""

    job: Job
    status: str
    seconds: float = 0.0
    message: str = ""


def run_job(job: Job, args: argparse.Namespace, runner: Runner) -> Outcome:
    """Train (if needed) and evaluate one job; never raises for a failed subprocess.

    :param job: the run.
    :param args: parsed command line.
    :param runner: runs one command (:meth:`Processes.run`).
    """
    if job.is_complete():
        return Outcome(job, "skipped")
    start = time.perf_counter()
    run_dir = job.run_dir() if job.trained else None
    if job.trained and run_dir is None:
        partial = job.resumable_run_dir()
        log = job.log_folder / "train.log"
        if partial is not None:
            # an interrupted run with a checkpoint goes on in its own folder instead of training from zero
            rc = runner(_resume_command(partial, args), log)
        else:
            # a partial run without a checkpoint: train.py would open a new exp folder beside it
            shutil.rmtree(job.log_folder / job.algo, ignore_errors=True)
            job.log_folder.mkdir(parents=True, exist_ok=True)
            (job.log_folder / BUDGET_FILE).write_text(json.dumps(_job_budget(job, args)))
            rc = runner(_train_command(job, args), log)
        run_dir = job.run_dir()
        if rc != 0 or run_dir is None:
            return Outcome(job, "failed", time.perf_counter() - start, f"train.py exit {rc}, see {log}")
    log = job.log_folder / "eval.log"
    rc = runner(_eval_command(job, args, run_dir), log)
    if rc != 0 or not (job.eval_dir / EVAL_FILE).is_file():
        return Outcome(job, "failed", time.perf_counter() - start, f"evaluate.py exit {rc}, see {log}")
    return Outcome(job, "done", time.perf_counter() - start)


def _job_budget(job: Job, args: argparse.Namespace) -> dict:
    """What a trained run was asked for; a rerun must ask for the same to reuse it."""
    budget = {"n_timesteps": args.n_timesteps, "env_kwargs": list(job.env_kwargs),
              "hyperparams": list(args.hyperparams)}  # fmt: skip
    # Only when set, so that the studies recorded before these options stay resumable.
    if job.env != ENV_ID:
        budget["env"] = job.env
    if args.warm_start:
        budget["warm_start"] = args.warm_start
    return budget


def check_budgets(jobs: Sequence[Job], args: argparse.Namespace) -> None:
    """Refuse to mix budgets: runs already trained in the output folder must match this command line.

    :raises SystemExit: naming the first mismatching run.
    """
    for job in jobs:
        path = job.log_folder / BUDGET_FILE
        if job.trained and path.is_file():
            old, new = json.loads(path.read_text()), _job_budget(job, args)
            if old != new:
                raise SystemExit(
                    f"{job.describe()} in {job.log_folder} was trained with {old}, this command asks for {new}: "
                    "use another --output-dir (or the same arguments to resume)"
                )


def _cost(job: Job) -> tuple[int, int]:
    # longest first (more followers, then trained before scripted) so the last job to start is short
    followers = int(next((kw.split(":", 1)[1] for kw in job.env_kwargs if kw.startswith("n_followers:")), 0))
    return -int(job.trained), -followers


def run_grid(jobs: Sequence[Job], args: argparse.Namespace, runner: Runner | None = None) -> list[Outcome]:
    """Run the jobs, ``args.n_jobs`` at a time, printing one line per finished job.

    :param jobs: the grid.
    :param args: parsed command line.
    :param runner: command runner (default: subprocesses with ``args.run_timeout``).
    :return: the outcomes, in completion order.
    :raises KeyboardInterrupt: after Ctrl-C, once the queued runs are cancelled and the live ones stopped.
    """
    processes = Processes()
    if runner is None:

        def runner(cmd: Sequence[str], log: Path) -> int:
            return processes.run(cmd, log, args.run_timeout)

    todo = sorted(jobs, key=_cost)
    outcomes: list[Outcome] = []
    pool = ThreadPoolExecutor(max_workers=args.n_jobs)  # threads only wait on subprocesses
    futures = {pool.submit(run_job, job, args, runner): job for job in todo}
    try:
        for i, future in enumerate(as_completed(futures), 1):
            try:
                outcome = future.result()
            except Exception as err:  # one broken run (a full disk, say) must not stop the others
                outcome = Outcome(futures[future], "failed", message=f"{type(err).__name__}: {err}")
            outcomes.append(outcome)
            note = f" in {outcome.seconds:.0f} s" if outcome.status != "skipped" else ""
            extra = f": {outcome.message}" if outcome.message else ""
            print(f"[{i}/{len(todo)}] {outcome.job.describe()}: {outcome.status}{note}{extra}", flush=True)
    except KeyboardInterrupt:
        # Without this, leaving the pool would wait for every queued run to train.
        cancelled = sum(future.cancel() for future in futures)
        live = processes.interrupt()
        print(f"Interrupted: {cancelled} queued run(s) cancelled, {live} live run(s) stopping (their models are "
              "saved); rerun the same command to resume.", flush=True)  # fmt: skip
        pool.shutdown(wait=True)  # the live runs' threads return once their processes exit
        raise
    pool.shutdown(wait=True)
    return outcomes


def collect(grid: Grid, args: argparse.Namespace) -> Study:
    """Load every complete run into a :class:`~study_results.Study`; incomplete ones are listed as missing.

    :param grid: the study's runs.
    :param args: parsed command line.
    """
    loaded: dict[Job, RunResult] = {}
    missing: list[str] = []
    for job in grid.jobs:
        if not job.is_complete():
            missing.append(f"{job.describe()}: no result")
            continue
        try:
            loaded[job] = load_run(job.eval_dir / EVAL_FILE, job.run_dir(), job.seed)
        except (OSError, ValueError, KeyError) as err:
            missing.append(f"{job.describe()}: unreadable ({err})")

    def results(group: dict[str, tuple[Job, ...]]) -> dict[str, list[RunResult]]:
        return {algo: [loaded[j] for j in jobs if j in loaded] for algo, jobs in group.items()}

    budget = Budget(
        n_timesteps=args.n_timesteps,
        seeds=tuple(args.seeds),
        eval_episodes=args.eval_episodes,
        scalability_seeds=tuple(args.scalability_seeds) if args.scalability else (),
        env_kwargs=tuple(args.env_kwargs),
        hyperparams=tuple(args.hyperparams),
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
    parser.add_argument("--output-dir", default="results/compare", help="where runs, tables and figures go")
    parser.add_argument("--env", default=ENV_ID, choices=["urban_inspection_v0", "urban_inspection_v1"],
                        help=f"the task of every run (default {ENV_ID})")
    parser.add_argument("--warm-start", default="", choices=["", "planner"],
                        help="passed to train.py: warm-start every learned run from the scripted planner (PE-MADDPG "
                             "and the MADDPG variants only)")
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
    parser.add_argument("--num-threads", type=int, default=1,
                        help="torch threads of each run, passed to train.py and evaluate.py (default 1; see there)")
    parser.add_argument("--report-only", action="store_true", help="rebuild tables and figures; run nothing")
    args = parser.parse_args(argv)
    for option in ("algos", "scalability_algos"):
        unknown = [a for a in getattr(args, option) if a not in LEARNED_ALGOS]
        if unknown:
            parser.error(f"--{option.replace('_', '-')}: unknown algo(s) {unknown}; choose from {list(LEARNED_ALGOS)}")
    if args.warm_start:
        algos = [*args.algos, *(ABLATION_ALGOS if args.ablation else ()), *(args.scalability_algos if args.scalability
                                                                          else ())]  # fmt: skip
        cannot = sorted(set(algos) - set(WARM_STARTABLE))
        if cannot:
            parser.error(f"--warm-start: {cannot} cannot warm-start; pass --algos among {list(WARM_STARTABLE)}")
    for option in ("algos", "seeds", "scalability", "scalability_algos", "scalability_seeds"):
        values = getattr(args, option)
        if len(set(values)) != len(values):
            parser.error(f"--{option.replace('_', '-')} has duplicates: {values}")
    try:
        for item in args.env_kwargs:
            _kwarg_key(item)
        for item in args.hyperparams:
            if ":" not in item:
                raise ValueError(f"-params items must be key:value, got {item!r}")
    except ValueError as err:
        parser.error(str(err))
    return args


def main(argv: Sequence[str] | None = None, runner: Runner | None = None) -> int:
    """Run the study (unless ``--report-only``) and write its report.

    :param argv: command-line arguments.
    :param runner: command runner, for tests (default: subprocesses).
    :return: 0, 1 when a run failed, 130 when interrupted (Ctrl-C).
    """
    args = parse_args(argv)
    grid = build_grid(args)
    check_budgets(grid.jobs, args)
    failed: list[Outcome] = []
    if not args.report_only:
        todo = sum(not j.is_complete() for j in grid.jobs)
        print(f"{len(grid.jobs)} runs, {len(grid.jobs) - todo} already complete, {args.n_jobs} at a time", flush=True)
        start = time.perf_counter()
        try:
            failed = [o for o in run_grid(grid.jobs, args, runner) if o.status == "failed"]
        except KeyboardInterrupt:
            return EXIT_INTERRUPTED
        print(f"grid finished in {time.perf_counter() - start:.0f} s", flush=True)
    study = collect(grid, args)
    written = write_report(Path(args.output_dir), study)
    print(f"report: {Path(args.output_dir) / 'report.md'} ({len(written)} files)")
    for outcome in failed:
        print(f"FAILED {outcome.job.describe()} ({display_name(outcome.job.algo)}): {outcome.message}", file=sys.stderr)
    return int(bool(failed))


def cli() -> int:
    """``python zoo/compare.py``: a SIGTERM stops the comparison like a Ctrl-C; returns the exit status."""
    stop_on_sigterm()
    return main()
