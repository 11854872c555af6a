"""The runs of a comparison study as a resumable grid: one :class:`Job` per (algorithm, seed, env setting),
its folders, the ``train.py`` / ``evaluate.py`` commands it needs, and running them ``--n-jobs`` at a time as
subprocesses (``processes.py``) that an interrupt stops cleanly; the runs import torch, this module does not
(``study_results.py`` does, through ``pemaddpg_zoo.episodes``). rl_zoo3 has no multi-run grid (its ``scripts/``
run one experiment each); ``compare.py`` is the command line over this module.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from pemaddpg_zoo.commandline import DEFAULT_EVAL_FREQ
from processes import Processes
from study_results import BASELINE, EvaluatedModel
from urban_uav import EnvConfig

ZOO_DIR = Path(__file__).resolve().parents[1]  # zoo/, the entry scripts


REPO_ROOT = ZOO_DIR.parent


#: The task of every run unless ``--env`` says otherwise: v2, the task the committed studies learn.
ENV_ID = "urban_inspection_v2"
#: The task of a run whose budget file names none: the studies recorded before ``--env`` (``results/short_budget``,
#: ``results/medium_budget``) trained on v0, and a v0 run still records no env, so that they stay resumable.
UNRECORDED_ENV = "urban_inspection_v0"


#: The ablation table's rows in the paper's order (section 5.6).
ABLATION_ALGOS = (BASELINE, "maddpg_noise", "maddpg_per", "maddpg_attention", "pemaddpg")


SCRIPTED = "scripted"


EVAL_FILE = "eval_metrics.json"


DONE_FILE = "training_complete.json"


#: compare.py's own record of the budget a run was trained with.
BUDGET_FILE = "compare_budget.json"


#: A run folder's complete checkpoints (``runs.CHECKPOINT_DIR`` and ``sb3_pemaddpg.common.checkpoints``' layout,
#: written here so that this module imports no torch itself).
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
    :param model: which model of the trained run to evaluate, into its own folder beside the final model's
        ``eval/`` (``study_results.EvaluatedModel.eval_dir_name``; the untrained planner keeps
        ``eval/``); a selected snapshot makes the run train with a snapshot at every evaluation.
    """

    algo: str
    seed: int | None
    setting: str
    env_kwargs: tuple[str, ...]
    root: Path
    env: str = ENV_ID
    model: EvaluatedModel = EvaluatedModel()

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
        return self.log_folder / self.evaluated.eval_dir_name

    @property
    def evaluated(self) -> EvaluatedModel:
        """The model its evaluation plays: :attr:`model` for a trained run; the planner has only itself."""
        return self.model if self.trained else self.model.of_planner()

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


def kwarg_key(item: str) -> str:
    if ":" not in item:
        raise ValueError(f"--env-kwargs items must be key:value, got {item!r}")
    return item.split(":", 1)[0]


def _setting_kwargs(env_kwargs: Sequence[str], n_followers: int | None) -> tuple[str, tuple[str, ...]]:
    """Folder name and env kwargs of the base setting (None) or of a scalability setting.

    The scalability setting with the base setting's follower count is the base setting itself, so
    its runs are shared rather than trained twice.
    """
    base = {kwarg_key(item): item for item in env_kwargs}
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

    :param args: parsed command line (``compare.parse_args``, which sets ``evaluated_model``).
    """
    root = Path(args.output_dir).resolve() / "runs"
    jobs: dict[tuple, Job] = {}

    def job(algo: str, seed: int | None, n_followers: int | None = None) -> Job:
        setting, kwargs = _setting_kwargs(args.env_kwargs, n_followers)
        return jobs.setdefault(
            (algo, seed, setting), Job(algo, seed, setting, kwargs, root, args.env, args.evaluated_model)
        )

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
    if job.evaluated.needs_snapshots:
        # A snapshot at every evaluation, so that the best validation point has a model to evaluate.
        eval_freq = DEFAULT_EVAL_FREQ if args.train_eval_freq is None else args.train_eval_freq
        cmd += ["--save-freq", str(eval_freq)]
    return cmd


def _resume_command(run_dir: Path, args: argparse.Namespace) -> list[str]:
    # Its own settings and budget come from the run folder.
    return [sys.executable, str(ZOO_DIR / "train.py"), "--resume", str(run_dir), "--num-threads", str(args.num_threads)]


def _eval_command(job: Job, args: argparse.Namespace, run_dir: Path | None) -> list[str]:
    cmd = [sys.executable, str(ZOO_DIR / "evaluate.py"), "--algo", job.algo, "--env", job.env]
    cmd += ["--run-dir", str(run_dir)] if run_dir is not None else ["-f", str(job.log_folder)]
    cmd += ["-n", str(args.eval_episodes), "--output-dir", str(job.eval_dir), "--num-threads", str(args.num_threads)]
    cmd += job.evaluated.evaluate_flags()
    if job.env_kwargs:
        cmd += ["--env-kwargs", *job.env_kwargs]
    return cmd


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
    :param runner: runs one command (``processes.Processes.run``).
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
    budget = {
        "n_timesteps": args.n_timesteps,
        "env_kwargs": list(job.env_kwargs),
        "hyperparams": list(args.hyperparams),
    }
    # Only when set, so that the studies recorded before these options stay resumable.
    if job.env != UNRECORDED_ENV:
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
    processes = Processes(REPO_ROOT)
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
        print(
            f"Interrupted: {cancelled} queued run(s) cancelled, {live} live run(s) stopping (their models are "
            "saved); rerun the same command to resume.",
            flush=True,
        )
        pool.shutdown(wait=True)  # the live runs' threads return once their processes exit
        raise
    pool.shutdown(wait=True)
    return outcomes
