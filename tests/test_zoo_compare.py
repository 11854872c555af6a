"""Tests of zoo/paper/compare.py and zoo/paper/report.py: statistics, the resumable grid, tables and figures.

Most tests replace ``train.py`` / ``evaluate.py`` by a fake runner that writes the files they would
write, so the grid logic and the report are checked in milliseconds; one end-to-end test runs a tiny
grid through the real scripts.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import os
import signal
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from conftest import SAFETY_TIMEOUT_S, default_sigint, processes_mentioning

from compare import main, parse_args
from study_grid import (
    BUDGET_FILE,
    DONE_FILE,
    ENV_ID,
    EVAL_FILE,
    REPO_ROOT,
    ZOO_DIR,
    _job_budget,
    build_grid,
)
from study_results import EvaluatedModel, convergence_episode, mean_std, moving_average

#: ``python zoo/paper/compare.py``, the command.
COMPARE_PY = ZOO_DIR / "paper" / "compare.py"

# ------------------------------------------------------------------------------------------ statistics


def test_moving_average_grows_then_slides():
    ma = moving_average(np.array([2.0, 4.0, 6.0, 8.0]), window=2)
    np.testing.assert_allclose(ma, [2.0, 3.0, 5.0, 7.0])
    with pytest.raises(ValueError, match="window"):
        moving_average(np.ones(3), window=0)


def test_convergence_episode_of_a_step_curve():
    # 100 episodes at 0, then 200 at 100: the full-window moving average reaches the band (5 % of
    # the range 0..100 around 100) once its window holds >= 48 of the new values, at episode 148
    rewards = np.concatenate([np.zeros(100), np.full(200, 100.0)])
    assert convergence_episode(rewards) == 148


def test_convergence_needs_a_window_of_stability_and_enough_episodes():
    rising = np.linspace(0.0, 100.0, 300)  # still moving at the end: never stays in the band
    assert convergence_episode(rising) is None
    assert convergence_episode(np.ones(99)) is None  # fewer than two windows
    assert convergence_episode(np.ones(100)) == 50  # flat: converged as soon as the window is full


def test_mean_std_is_over_finite_per_seed_values():
    mean, std, n = mean_std([80.0, 90.0, 100.0, math.nan])
    assert (mean, n) == (90.0, 3)
    assert std == pytest.approx(10.0)  # sample std (ddof=1)
    assert math.isnan(mean_std([5.0])[1])
    assert mean_std([math.nan])[2] == 0


# ------------------------------------------------------------------------------------ fake train/eval


def _flag(cmd: Sequence[str], flag: str) -> str:
    return cmd[list(cmd).index(flag) + 1]


class FakeRunner:
    """Writes what train.py / evaluate.py would write; MCR depends on the algo, FKR on the seed."""

    MCR = {"ddpg": 40.0, "mappo": 60.0, "maddpg": 70.0, "pemaddpg": 90.0, "scripted": 100.0}

    def __init__(self, fail: Sequence[str] = ()) -> None:
        self.calls: list[list[str]] = []
        self.fail = set(fail)

    def __call__(self, cmd: Sequence[str], log: Path) -> int:
        self.calls.append(list(cmd))
        algo = _flag(cmd, "--algo")
        if algo in self.fail:
            return 1
        if cmd[1].endswith("train.py"):
            seed = int(_flag(cmd, "--seed"))
            run = Path(_flag(cmd, "-f")) / algo / f"{_flag(cmd, '--env')}_1"  # train.py names it by the task
            run.mkdir(parents=True)
            rewards = np.full(120, 10.0 * (seed + 1)) + (100.0 if algo == "pemaddpg" else 0.0)
            with open(run / "episodes.csv", "w", newline="") as f:
                writer = csv.writer(f)
                writer.writerow(["episode", "timesteps", "team_reward"])
                writer.writerows([i + 1, 10 * (i + 1), r] for i, r in enumerate(rewards))
            done = {"num_timesteps": int(_flag(cmd, "-n")), "wall_time_s": 2.0, "algo": algo, "seed": seed}
            (run / "training_complete.json").write_text(json.dumps(done))
            return 0
        out = Path(_flag(cmd, "--output-dir"))
        out.mkdir(parents=True, exist_ok=True)
        seed = int(Path(out).parent.name.split("_")[-1]) if algo != "scripted" else 0
        no_success = self.MCR.get(algo, 50.0) == 0
        aggregate = {
            "MCR": self.MCR.get(algo, 50.0),
            "OAR": 100.0,
            "FKR": 10.0 * seed,
            "FT": None if no_success else 300.0 + seed,
            "FD": float("nan") if no_success else 900.0,
            "EP": None if no_success else 4.0,
            "n_success": 0 if no_success else 1,
        }
        ev = {"aggregate": aggregate, "episodes": [], "algo": algo, "env": _flag(cmd, "--env"), "n_episodes": 5}
        (out / "eval_metrics.json").write_text(json.dumps(ev))
        return 0


def _argv(out: Path, *extra: str) -> list[str]:
    return ["--output-dir", str(out), "-n", "500", "--eval-episodes", "5", "--seeds", "0", "1", "2", *extra]


def test_grid_runs_everything_then_skips_it_on_rerun(tmp_path):
    runner = FakeRunner()
    assert main(_argv(tmp_path, "--scripted"), runner=runner) == 0
    # 4 algos x 3 seeds (train + eval) + the scripted planner (eval only)
    assert len(runner.calls) == 4 * 3 * 2 + 1
    for name in ("comparison.md", "comparison.csv", "training.md", "training_curves.png", "report.md", "summary.json"):
        assert (tmp_path / name).is_file(), name
    table = (tmp_path / "comparison.md").read_text()
    assert "500 environment steps per training run" in table and "{0, 1, 2}" in table
    rows = {line.split("|")[1].strip(): line for line in table.splitlines() if line.startswith("| ")}
    assert set(rows) >= {"DDPG", "MAPPO", "MADDPG", "PE-MADDPG", "Scripted planner"}
    # FKR per seed is 0, 10, 20: mean +- sample std over seeds, not over episodes
    assert "| 10.0 ± 10.0 |" in rows["MADDPG"]
    assert "± " not in rows["Scripted planner"]  # one untrained run: no spread to show

    rerun = FakeRunner()
    assert main(_argv(tmp_path, "--scripted"), runner=rerun) == 0
    assert rerun.calls == []


def test_failed_run_is_reported_and_retried(tmp_path, capsys):
    assert main(_argv(tmp_path), runner=FakeRunner(fail=["mappo"])) == 1
    assert "FAILED mappo seed 0" in capsys.readouterr().err
    report = (tmp_path / "report.md").read_text()
    assert "mappo seed 1 [base]: no result" in report
    assert "| MAPPO |" not in (tmp_path / "comparison.md").read_text()
    assert "| PE-MADDPG |" in (tmp_path / "comparison.md").read_text()

    retry = FakeRunner()
    assert main(_argv(tmp_path), runner=retry) == 0
    assert {_flag(c, "--algo") for c in retry.calls} == {"mappo"}
    assert "| MAPPO |" in (tmp_path / "comparison.md").read_text()


def test_partial_training_run_is_trained_again(tmp_path):
    args = parse_args(_argv(tmp_path, "--algos", "maddpg", "--seeds", "0"))
    (job,) = build_grid(args).jobs
    partial = job.log_folder / "maddpg" / f"{ENV_ID}_1"
    partial.mkdir(parents=True)
    (partial / "episodes.csv").write_text("episode,timesteps,team_reward\n")
    runner = FakeRunner()
    assert main(_argv(tmp_path, "--algos", "maddpg", "--seeds", "0"), runner=runner) == 0
    assert job.run_dir() == partial  # same exp folder: the partial one was removed, not kept beside
    assert len(runner.calls) == 2


def test_trained_but_not_evaluated_run_is_only_evaluated(tmp_path):
    argv = _argv(tmp_path, "--algos", "pemaddpg", "--seeds", "0")
    main(argv, runner=FakeRunner())
    (job,) = build_grid(parse_args(argv)).jobs
    (job.eval_dir / "eval_metrics.json").unlink()
    runner = FakeRunner()
    assert main(argv, runner=runner) == 0
    assert [Path(c[1]).name for c in runner.calls] == ["evaluate.py"]
    assert _flag(runner.calls[0], "--run-dir") == str(job.run_dir())


def test_ablation_and_training_tables(tmp_path):
    assert main(_argv(tmp_path, "--ablation"), runner=FakeRunner()) == 0
    ablation = (tmp_path / "ablation.md").read_text()
    variants = [line.split("|")[1].strip() for line in ablation.splitlines() if line.startswith("| ")][1:]
    assert variants == ["MADDPG-Baseline", "MADDPG-Noise", "MADDPG-PER", "MADDPG-Attention", "PE-MADDPG"]
    assert "Entropy" not in ablation.split("\n\n", 2)[-1].split("|", 1)[-1]  # named only in the note
    # FT/FD/EP: no seed of a variant without success contributes; here all have one
    records = {r["algo"]: r for r in csv.DictReader(open(tmp_path / "training.csv"))}
    # rewards 10, 20, 30 per seed (+100 for PE-MADDPG): improvement (120 - 20) / 20
    assert float(records["maddpg"]["avg_reward_last50"]) == pytest.approx(20.0)
    assert float(records["pemaddpg"]["improvement_vs_baseline"]) == pytest.approx(5.0)
    assert float(records["maddpg"]["improvement_vs_baseline"]) == 0.0
    training = (tmp_path / "training.md").read_text()
    assert "+500.00%" in training and "50 ± 0 (3/3)" in training  # flat curves converge at once
    # each seed trained once even though MADDPG and PE-MADDPG are in both tables
    assert len(build_grid(parse_args(_argv(tmp_path, "--ablation"))).jobs) == 7 * 3


def test_missing_success_metrics_are_dashes(tmp_path):
    runner = FakeRunner()
    runner.MCR = {**FakeRunner.MCR, "ddpg": 0.0}
    assert main(_argv(tmp_path, "--algos", "ddpg"), runner=runner) == 0
    row = next(line for line in (tmp_path / "comparison.md").read_text().splitlines() if line.startswith("| DDPG"))
    assert row.count("| — ") == 3 and row.endswith("| 3 (0) |")
    summary = json.loads((tmp_path / "summary.json").read_text())  # strict JSON: NaN written as null
    assert summary["comparison"][0]["FT"] is None


def test_scalability_shares_the_base_setting_and_reports_wall_time(tmp_path):
    argv = _argv(tmp_path, "--algos", "maddpg", "--scalability", "2", "4", "--scalability-seeds", "0")
    grid = build_grid(parse_args(argv))
    settings = sorted({(j.algo, j.seed, j.setting) for j in grid.jobs})
    # n_followers 2 is the env default, so its runs are the base setting's seed-0 runs
    assert ("pemaddpg", 0, "base") in settings and ("pemaddpg", 0, "n_followers_4") in settings
    assert not any(j.setting == "n_followers_2" for j in grid.jobs)
    runner = FakeRunner()
    assert main(argv, runner=runner) == 0
    four = [c for c in runner.calls if "n_followers:4" in c]
    assert len(four) == 4  # maddpg and pemaddpg, each train + eval, with the setting passed to both
    table = (tmp_path / "scalability.md").read_text()
    assert "| 4 | PE-MADDPG |" in table and "| 4.0 |" in table  # 2 s per 500 steps = 4 s per 1000
    assert (tmp_path / "scalability.png").stat().st_size > 0
    assert "![" in (tmp_path / "report.md").read_text()


def test_report_only_runs_nothing(tmp_path):
    main(_argv(tmp_path, "--algos", "maddpg"), runner=FakeRunner())
    (tmp_path / "comparison.md").unlink()
    never = FakeRunner(fail=["maddpg"])
    assert main([*_argv(tmp_path, "--algos", "maddpg", "pemaddpg"), "--report-only"], runner=never) == 0
    assert never.calls == []
    assert "| MADDPG |" in (tmp_path / "comparison.md").read_text()
    assert "pemaddpg seed 0 [base]: no result" in (tmp_path / "report.md").read_text()


def test_the_default_task_is_v2_and_v0_studies_recorded_without_an_env_stay_resumable(tmp_path):
    assert ENV_ID == "urban_inspection_v2" and parse_args(_argv(tmp_path)).env == ENV_ID
    # A study recorded before --env (results/short_budget): its budget files name no env, its runs are v0's.
    argv = _argv(tmp_path, "--algos", "maddpg", "--seeds", "0", "--env", "urban_inspection_v0")
    main(argv, runner=FakeRunner())
    (job,) = build_grid(parse_args(argv)).jobs
    assert "env" not in json.loads((job.log_folder / BUDGET_FILE).read_text())
    rerun = FakeRunner()
    assert main(argv, runner=rerun) == 0 and rerun.calls == []  # resumed: nothing to run again
    with pytest.raises(SystemExit, match="was trained with"):  # the default task is another one
        main(_argv(tmp_path, "--algos", "maddpg", "--seeds", "0"), runner=FakeRunner())
    v2 = tmp_path / "v2"
    main(_argv(v2, "--algos", "maddpg", "--seeds", "0"), runner=FakeRunner())
    (job,) = build_grid(parse_args(_argv(v2, "--algos", "maddpg", "--seeds", "0"))).jobs
    assert json.loads((job.log_folder / BUDGET_FILE).read_text())["env"] == "urban_inspection_v2"


def test_runs_of_another_budget_are_refused(tmp_path):
    main(_argv(tmp_path, "--algos", "maddpg", "--seeds", "0"), runner=FakeRunner())
    runner = FakeRunner()
    with pytest.raises(SystemExit, match="was trained with"):
        main([*_argv(tmp_path, "--algos", "maddpg", "--seeds", "0"), "-n", "900"], runner=runner)
    assert runner.calls == []


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--algos", "sac"], "unknown algo"),
        (["--env-kwargs", "n_followers=4"], "key:value"),
        (["-params", "batch_size"], "key:value"),
        (["--seeds", "0", "0"], "duplicates"),
        (["-n", "0"], "must be > 0"),
        (["--load-best", "--train-eval-freq", "0"], "--load-best needs evaluations during training"),
    ],
)
def test_bad_input_fails_before_running(tmp_path, capsys, extra, message):
    with pytest.raises(SystemExit):
        main(["--output-dir", str(tmp_path), *extra], runner=FakeRunner())
    assert message in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_unreadable_eval_file_is_named(tmp_path):
    argv = _argv(tmp_path, "--algos", "maddpg", "--seeds", "0")
    main(argv, runner=FakeRunner())
    (job,) = build_grid(parse_args(argv)).jobs
    (job.eval_dir / "eval_metrics.json").write_text(json.dumps({"aggregate": {"MCR": 1.0}}))
    main([*argv, "--report-only"])
    assert "unreadable" in (tmp_path / "report.md").read_text() and "lacks" in (tmp_path / "report.md").read_text()


# ------------------------------------------------------------------------------------------ end to end


@pytest.mark.slow
@pytest.mark.skipif(
    not (ZOO_DIR / "train.py").is_file() or not (ZOO_DIR / "evaluate.py").is_file(),
    reason="needs zoo/train.py and zoo/evaluate.py",
)
def test_tiny_grid_through_the_real_scripts(tmp_path):
    argv = [
        sys.executable,
        str(COMPARE_PY),
        *_argv(tmp_path, "--algos", "maddpg", "pemaddpg", "--seeds", "0", "--scripted"),
        "-n",
        "300",
        "--eval-episodes",
        "2",
        "--n-jobs",
        "2",
        "--env-kwargs",
        "max_steps:100",
        "--train-eval-freq",
        "0",
        "--train-eval-episodes",
        "1",
        "-params",
        "learning_starts:100",
        "batch_size:32",
        "policy_kwargs:dict(net_arch=[16, 16])",
    ]
    first = subprocess.run(argv, cwd=REPO_ROOT, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stdout + first.stderr
    assert "3 runs, 0 already complete" in first.stdout
    table = (tmp_path / "comparison.md").read_text()
    assert "| MADDPG |" in table and "| PE-MADDPG |" in table and "| Scripted planner |" in table
    assert (tmp_path / "training_curves.png").is_file()
    again = subprocess.run(argv, cwd=REPO_ROOT, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stdout + again.stderr
    assert "3 runs, 3 already complete" in again.stdout and again.stdout.count(": skipped") == 3


def ignore_sigint() -> None:
    """``preexec_fn``: start as a non-interactive shell starts a background job, with SIGINT ignored."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@pytest.mark.slow
@pytest.mark.parametrize("stop", ["ctrl-c", "sigterm-in-background"])
def test_a_real_interrupt_cancels_queued_runs_stops_live_ones_and_a_rerun_resumes(tmp_path, wait_until, stop):
    # A budget no run finishes: the interrupt is what ends it. Seed 2 is complete already, seed 1 queued.
    # "ctrl-c": SIGINT to the whole group, as a terminal sends it. "sigterm-in-background": SIGTERM to
    # compare.py alone, started with SIGINT ignored (its runs inherit that): it must forward SIGTERM.
    options = [
        "--output-dir",
        str(tmp_path),
        "--algos",
        "maddpg",
        "--seeds",
        "0",
        "1",
        "2",
        "-n",
        "10000000",
        "--eval-episodes",
        "1",
        "--n-jobs",
        "1",
        "--env-kwargs",
        "max_steps:50",
        "--train-eval-freq",
        "0",
        "-params",
        "learning_starts:20",
        "batch_size:16",
        "buffer_size:1000",
        "policy_kwargs:dict(net_arch=[8])",
    ]
    args = parse_args(options)
    first, queued, done = build_grid(args).jobs
    (done.log_folder / "maddpg" / f"{ENV_ID}_1").mkdir(parents=True)
    (done.log_folder / "maddpg" / f"{ENV_ID}_1" / DONE_FILE).write_text("{}")
    done.eval_dir.mkdir(parents=True)
    (done.eval_dir / EVAL_FILE).write_text("{}")
    (done.log_folder / BUDGET_FILE).write_text(json.dumps(_job_budget(done, args)))
    run_dir = first.log_folder / "maddpg" / f"{ENV_ID}_1"
    model = run_dir / f"{ENV_ID}.zip"

    def training(rerun: bool) -> bool:
        # An episode logged (by the first attempt; by the rerun, which resumes the run from the checkpoint the
        # first one wrote on Ctrl-C, an episode after the resume).
        episodes = run_dir / "episodes.csv"
        if not episodes.is_file() or len(episodes.read_text().splitlines()) < 2:
            return False
        log = (first.log_folder / "train.log").read_text()
        return not rerun or ("Resuming" in log and len(episodes.read_text().splitlines()) > first_rows)

    first_rows = 0
    for attempt in ("first", "rerun"):
        log = tmp_path / f"compare_{attempt}.log"
        with open(log, "w") as out:
            process = subprocess.Popen(
                [sys.executable, str(COMPARE_PY), *options],
                cwd=REPO_ROOT,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=default_sigint if stop == "ctrl-c" else ignore_sigint,
            )
        try:
            wait_until(functools.partial(training, attempt == "rerun"), process, "training of the first run", log)
            if stop == "ctrl-c":
                os.killpg(process.pid, signal.SIGINT)  # a terminal's Ctrl-C
            else:
                process.send_signal(signal.SIGTERM)  # `kill <pid>`, a scheduler's preemption
            assert process.wait(timeout=SAFETY_TIMEOUT_S) == 130, log.read_text()
        finally:
            if process.poll() is None:
                process.kill()
        output = log.read_text()
        assert "3 runs, 1 already complete" in output, output
        assert "Interrupted: 2 queued run(s) cancelled, 1 live run(s) stopping" in output, output
        assert "Traceback" not in output and not (tmp_path / "report.md").exists()
        # The live run was stopped, not left behind, and it saved its model; the queued one never started.
        assert processes_mentioning(str(first.log_folder)) == []
        assert "Interrupted: saving the model" in (first.log_folder / "train.log").read_text()
        assert model.is_file() and not (run_dir / DONE_FILE).exists()
        assert not queued.log_folder.exists()
        # The stop wrote a checkpoint: the rerun goes on from it in the same run folder.
        assert list((run_dir / "checkpoints").glob("checkpoint_*/progress.json"))
        assert not (first.log_folder / "maddpg" / f"{ENV_ID}_2").exists()
        first_rows = len((run_dir / "episodes.csv").read_text().splitlines())
    assert (first.log_folder / "train.log").read_text().count("Resuming") == 1


# ------------------------------------------------------------------------------ resume and new reports


def test_partial_run_with_a_checkpoint_is_resumed_not_retrained(tmp_path):
    argv = _argv(tmp_path, "--algos", "maddpg", "--seeds", "0")
    (job,) = build_grid(parse_args(argv)).jobs
    partial = job.log_folder / "maddpg" / f"{ENV_ID}_1"
    checkpoint = partial / "checkpoints" / "checkpoint_100"
    checkpoint.mkdir(parents=True)
    (checkpoint / "progress.json").write_text(json.dumps({"num_timesteps": 100, "total_timesteps": 500}))
    (partial / "episodes.csv").write_text("episode,timesteps,team_reward\n0,50,1.0\n")
    (job.log_folder / BUDGET_FILE).write_text(json.dumps(_job_budget(job, parse_args(argv))))

    class ResumingRunner(FakeRunner):
        def __call__(self, cmd, log):
            if "--resume" in cmd:
                self.calls.append(list(cmd))
                run = Path(_flag(cmd, "--resume"))
                done = {"num_timesteps": 500, "wall_time_s": 2.0, "algo": "maddpg", "seed": 0}
                (run / DONE_FILE).write_text(json.dumps(done))
                return 0
            return super().__call__(cmd, log)

    runner = ResumingRunner()
    assert main(argv, runner=runner) == 0
    assert runner.calls[0][1].endswith("train.py") and _flag(runner.calls[0], "--resume") == str(partial)
    assert "--algo" not in runner.calls[0]  # the run's own settings, from its folder
    assert (partial / "episodes.csv").is_file() and job.run_dir() == partial  # kept, not deleted
    assert [Path(c[1]).name for c in runner.calls] == ["train.py", "evaluate.py"]


class EpisodeRunner(FakeRunner):
    """FakeRunner whose evaluations have episodes (seeds, ends) and whose runs have a learning curve."""

    def __call__(self, cmd, log):
        rc = super().__call__(cmd, log)
        algo = _flag(cmd, "--algo")
        if cmd[1].endswith("train.py"):
            run = Path(_flag(cmd, "-f")) / algo / f"{ENV_ID}_1"
            mcr = 10.0 if algo == "maddpg" else 30.0
            (run / "eval_metrics.csv").write_text(f"timesteps,MCR\n100,0.0\n200,{mcr}\n")
            return rc
        out = Path(_flag(cmd, "--output-dir"))
        ev = json.loads((out / EVAL_FILE).read_text())
        ft = {"scripted": 300.0, "maddpg": 200.0, "pemaddpg": 150.0}[algo]
        ends = [("success", ""), ("success", ""), ("collision", "building"), ("out_of_bounds", "floor")]
        if algo == "scripted":
            ends = [("success", ""), ("timeout", ""), ("success", ""), ("success", "")]
        ev["episodes"] = [
            {
                "seed": 1_000_000 + i,
                "MCR": float(cause == "success"),
                "FT": ft + i,
                "FD": 900.0,
                "EP": 4.0,
                "end_cause": cause,
                "end_detail": detail,
            }
            for i, (cause, detail) in enumerate(ends)
        ]
        ev["aggregate"]["BVR"] = 25.0
        (out / EVAL_FILE).write_text(json.dumps(ev))
        return rc


@pytest.mark.slow
def test_reports_show_end_causes_paired_differences_and_learning_curves(tmp_path):
    argv = _argv(tmp_path, "--algos", "maddpg", "pemaddpg", "--seeds", "0", "1", "--scripted")
    assert main(argv, runner=EpisodeRunner()) == 0
    ends = (tmp_path / "end_causes.md").read_text()
    row = next(line for line in ends.splitlines() if line.startswith("| MADDPG |"))
    # Two seeds of 4 episodes: 4 successes, 2 building collisions, 2 floor exits; BVR beside OAR.
    assert "| 100.0 ± 0.0 | 25.0 ± 0.0 | 8 | 4 |" in row
    assert "2 (building 2, uav 0)" in row and "2 (floor 2, ceiling 0, wall 0)" in row
    paired = (tmp_path / "paired.md").read_text()
    row = next(line for line in paired.splitlines() if line.startswith("| PE-MADDPG |"))
    # Each run succeeds on seeds 1000000 and 1000001, the planner only on the first of them: FT 150 vs 300.
    assert "| 2 (2/2 seeds) | -150.0 ± 0.0 (vs 300.0) |" in row
    assert "| Scripted planner |" not in paired
    assert (tmp_path / "learning_curves.png").is_file()
    report = (tmp_path / "report.md").read_text()
    assert "![Learning curves](learning_curves.png)" in report and "## End causes" in report


def test_warm_start_is_passed_on_and_refused_for_algorithms_that_cannot(tmp_path, capsys):
    runner = FakeRunner()
    assert (
        main(
            _argv(
                tmp_path,
                "--algos",
                "pemaddpg",
                "--seeds",
                "0",
                "--warm-start",
                "planner",
                "--env",
                "urban_inspection_v0",
            ),
            runner=runner,
        )
        == 0
    )
    assert _flag(runner.calls[0], "--warm-start") == "planner"
    with pytest.raises(SystemExit):
        parse_args(_argv(tmp_path, "--algos", "mappo", "--warm-start", "planner"))
    assert "cannot warm-start" in capsys.readouterr().err


def test_load_best_evaluates_the_best_models_of_the_same_runs_and_reports_apart(tmp_path):
    argv = _argv(tmp_path, "--algos", "maddpg", "--seeds", "0", "1", "--scripted")
    assert main(argv, runner=FakeRunner()) == 0
    best = FakeRunner()
    assert main([*argv, "--load-best"], runner=best) == 0
    # training is shared: only the two trained runs are evaluated again, on best_model.zip, into eval_best/
    assert [Path(c[1]).name for c in best.calls] == ["evaluate.py", "evaluate.py"]
    for cmd in best.calls:
        assert "--load-best" in cmd and Path(_flag(cmd, "--output-dir")).name == "eval_best"
    table = (tmp_path / "best_model" / "comparison.md").read_text()
    assert "best validation model" in table and "| Scripted planner |" in table
    assert "best validation model" not in (tmp_path / "comparison.md").read_text()
    (scripted,) = [j for j in build_grid(parse_args([*argv, "--load-best"])).jobs if not j.trained]
    assert scripted.eval_dir.name == "eval"  # the planner has no best model: its one evaluation serves both


def test_the_test_split_evaluates_the_same_runs_once_on_the_test_seeds_and_reports_apart(tmp_path):
    argv = _argv(tmp_path, "--algos", "maddpg", "--seeds", "0", "--scripted")
    never = FakeRunner()
    with pytest.raises(SystemExit, match="have not finished training"):
        main([*argv, "--eval-split", "test"], runner=never)  # not before every run is trained
    assert never.calls == []
    assert main(argv, runner=FakeRunner()) == 0
    test = FakeRunner()
    assert main([*argv, "--eval-split", "test"], runner=test) == 0
    # training is shared: the trained run and the planner are evaluated again, on the test seeds, into eval_test/
    assert sorted(Path(c[1]).name for c in test.calls) == ["evaluate.py", "evaluate.py"]
    for cmd in test.calls:
        assert _flag(cmd, "--split") == "test" and Path(_flag(cmd, "--output-dir")).name == "eval_test"
    assert "test seeds" in (tmp_path / "test" / "comparison.md").read_text()
    assert "test seeds" not in (tmp_path / "comparison.md").read_text()
    again = FakeRunner()
    assert main([*argv, "--eval-split", "test"], runner=again) == 0 and again.calls == []  # looked at once


def test_select_checkpoint_trains_with_snapshots_and_evaluates_the_selected_ones_apart(tmp_path):
    argv = _argv(
        tmp_path,
        "--algos",
        "maddpg",
        "--seeds",
        "0",
        "--scripted",
        "--train-eval-freq",
        "250",
        "--select-checkpoint",
        "MCR",
    )
    runner = FakeRunner()
    assert main(argv, runner=runner) == 0
    train_cmd, eval_cmd, scripted_cmd = sorted(runner.calls, key=lambda c: (Path(c[1]).name != "train.py", c))
    assert _flag(train_cmd, "--save-freq") == "250"  # a snapshot at every evaluation during training
    assert _flag(eval_cmd, "--select-checkpoint") == "MCR" and Path(_flag(eval_cmd, "--output-dir")).name == (
        "eval_select_MCR"
    )
    assert "--select-checkpoint" not in scripted_cmd and Path(_flag(scripted_cmd, "--output-dir")).name == "eval"
    table = (tmp_path / "selected_MCR" / "comparison.md").read_text()
    assert "snapshot at the best validation MCR" in table and "| Scripted planner |" in table
    assert not (tmp_path / "comparison.md").exists()
    with pytest.raises(SystemExit):
        parse_args([*argv, "--load-best"])


def test_the_evaluated_model_is_one_choice_with_its_folders_and_flags():
    final, best = EvaluatedModel(), EvaluatedModel.from_flags(True, None)
    selected = EvaluatedModel.from_flags(False, "MCR")
    assert EvaluatedModel.from_flags(False, None) == final
    assert [m.eval_dir_name for m in (final, best, selected)] == ["eval", "eval_best", "eval_select_MCR"]
    assert [m.report_subdir for m in (final, best, selected)] == ["", "best_model", "selected_MCR"]
    flags = [m.evaluate_flags() for m in (final, best, selected)]
    assert flags == [
        ["--split", "dev"],
        ["--load-best", "--split", "dev"],
        ["--select-checkpoint", "MCR", "--split", "dev"],
    ]
    best_test = EvaluatedModel.from_flags(True, None, "test")
    assert (best_test.eval_dir_name, best_test.report_subdir) == ("eval_best_test", "test/best_model")
    assert best_test.evaluate_flags() == ["--load-best", "--split", "test"]
    assert best_test.of_planner() == EvaluatedModel(split="test") and "test seeds" in best_test.label()
    with pytest.raises(ValueError, match="split must be one of"):
        EvaluatedModel(split="train")
    assert [m.needs_snapshots for m in (final, best, selected)] == [False, False, True]
    with pytest.raises(ValueError, match="two ways"):
        EvaluatedModel.from_flags(True, "MCR")
    with pytest.raises(ValueError, match="metric goes with kind 'selected'"):
        EvaluatedModel("best", "MCR")
    with pytest.raises(ValueError, match="metric goes with kind 'selected'"):
        EvaluatedModel("selected")
    with pytest.raises(ValueError, match="kind must be one of"):
        EvaluatedModel("latest")
