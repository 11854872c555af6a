"""zoo/train.py: every algo trains and writes the run folder contract; resume, Ctrl-C and bad input."""

import csv
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th
import yaml
from conftest import SAFETY_TIMEOUT_S, default_sigint

from pemaddpg_zoo import callbacks, registry, runs, snapshots, train
from pemaddpg_zoo.episodes import END_COUNT_KEYS, EPISODE_COLUMNS, METRIC_KEYS, play_episodes
from pemaddpg_zoo.hyperparams import resolve_hyperparams
from sb3_pemaddpg import MADDPG

REPO = Path(__file__).resolve().parent.parent
#: The task of train.py without --env (every run below but the named ones).
DEFAULT_ENV = registry.DEFAULT_ENV

#: Tiny networks and short episodes: a few hundred steps run in seconds.
ENV_KWARGS = ["--env-kwargs", "max_steps:50"]
OFF_POLICY = ["policy_kwargs:dict(net_arch=[8])", "buffer_size:1000", "batch_size:16", "learning_starts:20"]
TINY_PARAMS = {
    "mappo": ["policy_kwargs:dict(net_arch=[8])", "n_steps:50", "batch_size:50", "n_epochs:1"],
    **{algo: OFF_POLICY for algo in ("pemaddpg", "maddpg", "maddpg_per", "maddpg_noise", "maddpg_attention", "ddpg")},
}
assert set(TINY_PARAMS) == set(registry.ALGOS)


def tiny_args(algo: str, log_folder, n_timesteps: int = 200, *extra: str) -> list[str]:
    common = ["-f", str(log_folder), "--seed", "0", "--verbose", "0", "--eval-freq", "100", "--eval-episodes", "1"]
    return ["--algo", algo, "-n", str(n_timesteps), *common, *ENV_KWARGS, "-params", *TINY_PARAMS[algo], *extra]


def read_csv(path):
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


@pytest.mark.slow
@pytest.mark.parametrize("algo", sorted(registry.ALGOS))
def test_each_algo_writes_the_run_folder(algo, tmp_path, capsys):
    result = train.main(tiny_args(algo, tmp_path, 200, "--save-freq", "100"))
    run_dir = tmp_path / algo / f"{DEFAULT_ENV}_1"
    assert result.completed and result.run_dir == run_dir
    # Snapshots are named in environment steps, as the evaluations (SB3 counts agent transitions for ddpg, mappo).
    assert snapshots.snapshot_steps(run_dir) == [100, 200]
    for name in (
        f"{DEFAULT_ENV}.zip",
        "best_model.zip",
        "config.yml",
        "evaluations.npz",
        "eval_metrics.csv",
        "episodes.csv",
        "training_complete.json",
    ):
        assert (run_dir / name).is_file(), name
    assert list(run_dir.glob("*.monitor.csv"))

    done = json.loads((run_dir / "training_complete.json").read_text())
    assert set(done) == {"num_timesteps", "wall_time_s", "steps_per_second", "algo", "env", "seed"}
    # Environment steps for every algo, also when each agent is a sub-env (ddpg, mappo).
    assert done["num_timesteps"] == 200 and done["algo"] == algo and done["seed"] == 0

    episodes = read_csv(run_dir / "episodes.csv")
    assert list(episodes[0]) == list(EPISODE_COLUMNS)
    # One row per team episode (max_steps 50: at least 4 in 200 steps), not one per agent.
    assert len(episodes) >= 4 and [int(row["episode"]) for row in episodes] == list(range(len(episodes)))
    assert all(int(row["timesteps"]) <= 200 for row in episodes)
    assert {row["end_cause"] for row in episodes} <= {"success", "collision", "out_of_bounds", "timeout"}

    evals = read_csv(run_dir / "eval_metrics.csv")
    assert [int(row["timesteps"]) for row in evals] == [100, 200]
    assert np.load(run_dir / "evaluations.npz")["timesteps"].tolist() == [100, 200]
    out = capsys.readouterr().out
    for metric in METRIC_KEYS:
        assert metric in out
    assert "BVR" in out and "end causes (episodes)" in out and "out_of_bounds" in out


@pytest.mark.slow
def test_resume_continues_the_step_counter_and_the_episodes(tmp_path):
    first = train.main(tiny_args("maddpg", tmp_path, 150, "--save-replay-buffer"))
    assert (first.run_dir / "replay_buffer.pkl").is_file()
    resumed = train.main(tiny_args("maddpg", tmp_path, 100, "-i", str(first.run_dir / f"{DEFAULT_ENV}.zip")))
    assert resumed.run_dir.name == f"{DEFAULT_ENV}_2"
    assert resumed.model.num_timesteps == 250
    assert json.loads((resumed.run_dir / "training_complete.json").read_text())["num_timesteps"] == 250
    # The replay buffer was loaded: it holds the steps of both runs.
    assert resumed.model.replay_buffer.size() == 250
    before = read_csv(first.run_dir / "episodes.csv")
    after = read_csv(resumed.run_dir / "episodes.csv")
    assert after[: len(before)] == before and len(after) > len(before)
    assert [int(row["episode"]) for row in after] == list(range(len(after)))
    assert int(after[-1]["timesteps"]) > 150


@pytest.mark.slow
def test_ctrl_c_saves_the_model_without_training_complete(tmp_path, monkeypatch):
    def interrupt(self):
        if self.num_timesteps >= 60:
            raise KeyboardInterrupt
        return True

    monkeypatch.setattr(callbacks.EpisodeLogCallback, "_on_step", interrupt)
    result = train.main(tiny_args("pemaddpg", tmp_path, 200, "--save-replay-buffer"))
    assert not result.completed
    for name in (f"{DEFAULT_ENV}.zip", "replay_buffer.pkl", "config.yml"):
        assert (result.run_dir / name).is_file()
    assert not (result.run_dir / "training_complete.json").exists()
    monkeypatch.undo()
    resumed = train.main(
        tiny_args("pemaddpg", tmp_path, 40, "--eval-freq", "-1", "-i", str(result.run_dir / f"{DEFAULT_ENV}.zip"))
    )
    assert resumed.completed and resumed.model.num_timesteps == 60 + 40


def _group(pgid: int) -> list[int]:
    """The processes of a process group (Linux: from /proc)."""
    members = []
    for entry in os.listdir("/proc"):
        try:
            if entry.isdigit() and os.getpgid(int(entry)) == pgid:
                members.append(int(entry))
        except ProcessLookupError:
            pass
    return members


@pytest.mark.slow
@pytest.mark.parametrize(
    ("vec_env", "target"),
    [("dummy", "group"), ("subproc", "group"), ("subproc", "parent"), ("dummy", "parent-sigterm")],
)
def test_a_real_sigint_saves_the_model_and_exits_130(vec_env, target, tmp_path, wait_until):
    """
    SIGINT to the process group (a terminal's Ctrl-C: the SubprocVecEnv workers get it too) or to the parent
    only, or SIGTERM to the parent (``kill``, a scheduler): the model is saved, the workers are shut down
    cleanly, the exit status is 130.
    """
    argv = tiny_args("maddpg", tmp_path, 10_000_000, "--vec-env", vec_env, "--n-envs", "2", "--eval-freq", "-1")
    log = tmp_path / "train.log"
    with open(log, "w") as out:
        process = subprocess.Popen(
            [sys.executable, str(REPO / "zoo" / "train.py"), *argv],
            cwd=tmp_path,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            preexec_fn=default_sigint,
        )
    episodes = tmp_path / "maddpg" / f"{DEFAULT_ENV}_1" / "episodes.csv"

    def logged() -> int:
        return len(read_csv(episodes)) if episodes.is_file() else 0

    try:
        # Training is under way once an episode is logged (each env copy's episode lasts 50 steps).
        wait_until(lambda: logged() >= 1, process, "a logged training episode", log)
        if target == "group":
            # The workers alone first: they must ignore it, so that training goes on, episodes and all.
            for pid in set(_group(process.pid)) - {process.pid}:
                os.kill(pid, signal.SIGINT)
            seen = logged()
            wait_until(lambda: logged() >= seen + 2, process, "training after SIGINT to the env workers", log)
            os.killpg(process.pid, signal.SIGINT)
        else:
            process.send_signal(signal.SIGTERM if target == "parent-sigterm" else signal.SIGINT)
        assert process.wait(timeout=SAFETY_TIMEOUT_S) == 130, log.read_text()
        output = log.read_text()
        assert "Interrupted: saving the model" in output
        assert "Traceback" not in output and "Error" not in output, output
        assert not (episodes.parent / "training_complete.json").exists()
        assert MADDPG.load(episodes.parent / f"{DEFAULT_ENV}.zip").num_timesteps >= 50
        # No env worker outlives the run (the group holds the workers and the multiprocessing helpers).
        wait_until(lambda: not _group(process.pid), None, "the end of every process of the run")
    finally:
        if _group(process.pid):
            os.killpg(process.pid, signal.SIGKILL)


def test_hyperparams_resolution_uses_the_paper_settings():
    hyperparams, _ = resolve_hyperparams("pemaddpg", "urban_inspection_v0")
    assert hyperparams["learning_rate"] == 1e-4 and hyperparams["critic_learning_rate"] == 2e-4
    assert (hyperparams["tau"], hyperparams["gamma"], hyperparams["batch_size"]) == (0.005, 0.95, 128)
    assert hyperparams["buffer_size"] == 20_000 and hyperparams["n_timesteps"] == 500_000
    assert hyperparams["env_kwargs"] == {"max_steps": 1000}
    # --env-kwargs is merged over the YAML's, schedules use rl-zoo's format.
    hyperparams, _ = resolve_hyperparams(
        "maddpg", "urban_inspection_v0", overrides={"learning_rate": "lin_1e-3"}, env_kwargs={"n_followers": 3}
    )
    assert hyperparams["env_kwargs"] == {"max_steps": 1000, "n_followers": 3}
    for algo in registry.ALGOS:  # every YAML entry is valid for its algo
        for env_id in ("urban_inspection_v0", "mpe2.simple_spread_v4:parallel_env"):
            resolve_hyperparams(algo, env_id)


def _write_yaml(tmp_path, **entry) -> str:

    path = tmp_path / "bad.yml"
    path.write_text(yaml.safe_dump({DEFAULT_ENV: {"n_timesteps": 100, "policy": "MlpPolicy", **entry}}))
    return str(path)


@pytest.mark.parametrize(
    "case, match",
    [
        ("unknown_key", "Unknown hyperparameter 'learning_rat'"),
        ("unknown_algo", "Unknown algo 'maddpg_entropy'"),
        ("unknown_env", "Unknown env id 'urban_inspection_v9'"),
        ("bad_module", "cannot import module 'no_such_module'"),
        ("malformed_policy_kwargs", "Malformed policy_kwargs"),
        ("policy_kwargs_not_a_dict", "Malformed policy_kwargs"),
        ("fixed_setting", "fixes prioritized_replay=True"),
    ],
)
def test_bad_input_fails_early_naming_it(case, match, tmp_path):
    args = ["--algo", "maddpg", "-f", str(tmp_path / "logs"), "--verbose", "0"]
    if case == "unknown_key":
        args += ["-conf", _write_yaml(tmp_path, learning_rat=1e-3)]
    elif case == "unknown_algo":
        args[1] = "maddpg_entropy"
    elif case == "unknown_env":
        args += ["--env", "urban_inspection_v9"]
    elif case == "bad_module":
        args += ["--env", "no_such_module:parallel_env"]
    elif case == "malformed_policy_kwargs":
        args += ["-conf", _write_yaml(tmp_path, policy_kwargs="dict(net_arch=[64, 64]")]
    elif case == "policy_kwargs_not_a_dict":
        args += ["-conf", _write_yaml(tmp_path, policy_kwargs="[64, 64]")]
    else:
        args = ["--algo", "maddpg_per", "-f", str(tmp_path / "logs"), "-params", "prioritized_replay:False"]
    with pytest.raises(ValueError, match=match):
        train.main(args)
    assert not (tmp_path / "logs").exists()  # nothing was written


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (["--env-kwargs", "max_stepz:10"], "max_stepz"),
        (["--env", "mpe2.simple_spread_v4:parallel_env", "--env-kwargs", "continuous_actions:False"], "Discrete"),
    ],
)
def test_bad_env_input_fails_before_the_run_folder_is_made(extra, match, tmp_path):
    with pytest.raises((ValueError, TypeError), match=match):
        train.main(["--algo", "maddpg", "-n", "10", "-f", str(tmp_path / "logs"), "--verbose", "0", *extra])
    assert not (tmp_path / "logs").exists()  # no empty run folder


def test_resume_reads_the_config_as_data_never_as_code(tmp_path):
    params = [
        "policy_kwargs:dict(net_arch=[8], activation_fn=nn.Tanh)",
        "buffer_size:1000",
        "batch_size:16",
        "learning_starts:20",
    ]
    common = [
        "--algo",
        "maddpg",
        "-f",
        str(tmp_path),
        "--seed",
        "0",
        "--verbose",
        "0",
        "--eval-freq",
        "-1",
        "--eval-episodes",
        "1",
        *ENV_KWARGS,
    ]
    first = train.main([*common, "-n", "60", "-params", *params])
    config_path = first.run_dir / "config.yml"
    config = yaml.safe_load(config_path.read_text())
    # Classes are kept by name in a string that resume reads back as a literal.
    assert config["hyperparams"]["policy_kwargs"] == "dict(net_arch=[8], activation_fn=nn.Tanh)"
    model_zip = str(first.run_dir / f"{DEFAULT_ENV}.zip")
    resumed = train.main([*common, "-n", "20", "-i", model_zip])
    assert resumed.model.policy_kwargs["activation_fn"] is th.nn.Tanh

    # A planted expression is refused, not run (eval() would have created the file).
    planted = tmp_path / "planted"
    config["hyperparams"]["policy_kwargs"] = f"__import__('pathlib').Path({str(planted)!r}).touch() or dict()"
    config_path.write_text(yaml.safe_dump(config))
    with pytest.raises(ValueError, match="Malformed policy_kwargs"):
        train.main([*common, "-n", "20", "-i", model_zip])
    assert not planted.exists()


def test_malformed_command_line_value_names_it(capsys):
    with pytest.raises(SystemExit):
        train.parse_args(["-params", "policy_kwargs:dict(net_arch=[64"])
    assert "policy_kwargs" in capsys.readouterr().err


def test_third_party_env_by_module_factory(tmp_path):
    result = train.main(
        [
            "--algo",
            "maddpg",
            "--env",
            "mpe2.simple_spread_v4:parallel_env",
            "-n",
            "60",
            "-f",
            str(tmp_path),
            "--seed",
            "1",
            "--verbose",
            "0",
            "--eval-freq",
            "-1",
            "--eval-episodes",
            "1",
            "--env-kwargs",
            "max_cycles:20",
            "continuous_actions:True",
            "-params",
            *OFF_POLICY,
        ]
    )
    assert result.run_dir.name == "mpe2.simple_spread_v4-parallel_env_1"
    assert (result.run_dir / "mpe2.simple_spread_v4-parallel_env.zip").is_file()
    assert np.isnan(result.metrics["MCR"])  # no urban metrics, but a team reward
    assert np.isfinite(result.metrics["mean_reward"])


# ------------------------------------------------------------------------------ checkpoints and resume
def _stop_at(monkeypatch, steps: int, error: type[BaseException]) -> None:
    """Make the training stop once it has done ``steps`` env steps (Ctrl-C, or a crash that saves nothing)."""
    original = callbacks.EpisodeLogCallback._on_step

    def stop(self):
        if self.num_timesteps >= steps:
            raise error("stop")
        return original(self)

    monkeypatch.setattr(callbacks.EpisodeLogCallback, "_on_step", stop)


@pytest.mark.slow
def test_a_run_stopped_by_ctrl_c_resumes_in_its_folder_to_the_full_budget(tmp_path, monkeypatch):
    _stop_at(monkeypatch, 130, KeyboardInterrupt)
    stopped = train.main(
        tiny_args("maddpg", tmp_path, 300, "--checkpoint-freq", "100", "--save-freq", "100", "--keep-checkpoints")
    )
    assert not stopped.completed
    # The periodic checkpoint and the one written on Ctrl-C; the budget is recorded in them.
    checkpoints = stopped.run_dir / runs.CHECKPOINT_DIR
    assert sorted(p.name for p in checkpoints.iterdir()) == ["checkpoint_100", "checkpoint_130"]
    assert json.loads((checkpoints / "checkpoint_130" / "progress.json").read_text())["total_timesteps"] == 300
    before = read_csv(stopped.run_dir / "episodes.csv")
    monkeypatch.undo()

    # By exp id under -f/--algo/--env; the run's own settings and budget.
    resumed = train.main(["--resume", "1", "--algo", "maddpg", "-f", str(tmp_path), "--verbose", "0"])
    assert resumed.completed and resumed.run_dir == stopped.run_dir
    assert resumed.model.num_timesteps == 300
    assert json.loads((resumed.run_dir / "training_complete.json").read_text())["num_timesteps"] == 300
    assert not (tmp_path / "maddpg" / f"{DEFAULT_ENV}_2").exists()
    episodes = read_csv(resumed.run_dir / "episodes.csv")
    assert episodes[: len(before)] == before and len(episodes) > len(before)
    assert [int(row["episode"]) for row in episodes] == list(range(len(episodes)))
    # Evaluations and checkpoints at the uninterrupted run's steps, not 100 steps after the resume at 130.
    assert [int(row["timesteps"]) for row in read_csv(resumed.run_dir / "eval_metrics.csv")] == [100, 200, 300]
    assert sorted(p.name for p in checkpoints.iterdir()) == ["checkpoint_200", "checkpoint_300"]
    # The run's own model snapshots go on (its --save-freq), at the same steps as its evaluations.
    assert sorted(p.name for p in resumed.run_dir.glob("rl_model_*")) == [
        f"rl_model_{steps}_steps.zip" for steps in (100, 200, 300)
    ]
    # The first segment's Monitor file is kept beside the new one, both read by SB3's load_results.
    assert (resumed.run_dir / "0.before_130.monitor.csv").is_file() and (resumed.run_dir / "0.monitor.csv").is_file()
    config = yaml.safe_load((resumed.run_dir / "config.yml").read_text())
    assert config["resumes"][0]["checkpoint"] == "checkpoint_130" and config["resumes"][0]["num_timesteps"] == 130
    assert config["save_freq"] == 100


@pytest.mark.slow
def test_a_crashed_run_resumes_from_its_last_checkpoint_dropping_the_later_logs(tmp_path, monkeypatch):
    _stop_at(monkeypatch, 170, RuntimeError)  # no Ctrl-C handler: only the periodic checkpoint survives
    with pytest.raises(RuntimeError):
        train.main(tiny_args("pemaddpg", tmp_path, 200, "--checkpoint-freq", "100"))
    run_dir = tmp_path / "pemaddpg" / f"{DEFAULT_ENV}_1"
    assert max(int(row["timesteps"]) for row in read_csv(run_dir / "episodes.csv")) > 100  # logged after it
    assert sorted(p.name for p in (run_dir / runs.CHECKPOINT_DIR).iterdir()) == ["checkpoint_100"]
    assert not (run_dir / f"{DEFAULT_ENV}.zip").exists()
    monkeypatch.undo()

    resumed = train.main(
        ["--resume", str(run_dir / runs.CHECKPOINT_DIR / "checkpoint_100"), "--verbose", "0", "--save-freq", "100"]
    )
    assert resumed.completed and resumed.run_dir == run_dir and resumed.model.num_timesteps == 200
    # Snapshots asked for by the resume: from it on, and recorded for a later resume.
    assert [p.name for p in run_dir.glob("rl_model_*")] == ["rl_model_200_steps.zip"]
    assert yaml.safe_load((run_dir / "config.yml").read_text())["save_freq"] == 100
    episodes = read_csv(run_dir / "episodes.csv")
    # The episodes logged between the checkpoint and the crash are dropped: the resumed run replays those steps
    # (and logs them once, in order, numbered on from the checkpoint's episode count).
    steps = [int(row["timesteps"]) for row in episodes]
    assert steps == sorted(set(steps)) and steps[-1] <= 200
    assert [int(row["episode"]) for row in episodes] == list(range(len(episodes)))
    assert np.load(run_dir / "evaluations.npz")["timesteps"].tolist() == [100, 200]


def test_resume_refuses_a_finished_run_and_a_folder_without_checkpoints(tmp_path):
    done = train.main(tiny_args("maddpg", tmp_path, 100, "--checkpoint-freq", "50", "--eval-freq", "-1"))
    with pytest.raises(ValueError, match="finished its training"):
        train.main(["--resume", str(done.run_dir)])
    with pytest.raises(FileNotFoundError, match="not a run folder with checkpoints"):
        train.main(["--resume", str(tmp_path)])
    with pytest.raises(ValueError, match="no replay buffer to checkpoint"):
        train.main(tiny_args("mappo", tmp_path, 100, "--checkpoint-freq", "50"))


# ---------------------------------------------------------------------------------------- warm start
@pytest.mark.slow
def test_warm_start_from_the_planner_is_recorded_and_fills_the_demonstration_buffer(tmp_path):
    warm = [
        "--warm-start",
        "planner",
        "--demo-transitions",
        "120",
        "--bc-steps",
        "5",
        "--critic-warmup-steps",
        "5",
        "--anchor-decay-steps",
        "40",
        "--eval-freq",
        "-1",
    ]
    noisy_warm = [*warm, "--demo-noise", "0.1"]
    result = train.main(tiny_args("pemaddpg", tmp_path, 60, "--env", "urban_inspection_v1", *noisy_warm))
    assert result.completed and result.model.num_timesteps == 60  # the demonstrations' steps are not counted
    assert result.model.demonstration_buffer.size() == 120
    assert result.model.replay_buffer.size() == 120 + 60  # copied into the replay buffer too, by default
    config = yaml.safe_load((result.run_dir / "config.yml").read_text())
    assert config["warm_start"] == {
        "demonstrator": "planner",
        "seed": 0,
        "n_transitions": 120,
        "demonstration_noise": 0.1,
        "bc_steps": 5,
        "critic_warmup_steps": 5,
        "anchor_alpha": 2.5,
        "anchor_decay_steps": 40,
        "copy_to_replay": True,
        "query_demonstrator": False,
    }
    # The training's files hold its own episodes only, not the demonstrator's.
    assert all(int(row["timesteps"]) <= 60 for row in read_csv(result.run_dir / "episodes.csv"))
    monitor_rows = (result.run_dir / "0.monitor.csv").read_text().splitlines()[2:]
    assert sum(int(row.split(",")[1]) for row in monitor_rows) <= 60

    own = train.main(tiny_args("maddpg", tmp_path, 30, "--env", "urban_inspection_v1", *warm, "--no-demo-copy"))
    assert own.model.demonstration_buffer.size() == 120 and own.model.replay_buffer.size() == 30
    # The same first state (same seed), the planner's action perturbed only in the noisy recording.
    noisy, plain = result.model.demonstration_buffer, own.model.demonstration_buffer
    np.testing.assert_array_equal(noisy.observations[0], plain.observations[0])
    assert 0 < np.abs(noisy.actions[0] - plain.actions[0]).max() < 0.5


def test_a_queried_demonstrator_labels_the_anchor_and_is_reattached_on_resume(tmp_path, monkeypatch):
    from urban_uav import ScriptedPlanner

    warm = [
        "--warm-start",
        "planner",
        "--query-demonstrator",
        "--demo-transitions",
        "60",
        "--bc-steps",
        "2",
        "--critic-warmup-steps",
        "2",
        "--eval-freq",
        "-1",
        "--checkpoint-freq",
        "40",
    ]
    _stop_at(monkeypatch, 50, RuntimeError)  # a crash: only the periodic checkpoint survives
    with pytest.raises(RuntimeError):
        train.main(tiny_args("pemaddpg", tmp_path, 80, "--env", "urban_inspection_v1", *warm))
    monkeypatch.undo()
    run_dir = tmp_path / "pemaddpg" / "urban_inspection_v1_1"
    assert yaml.safe_load((run_dir / "config.yml").read_text())["warm_start"]["query_demonstrator"] is True
    asked = []
    original = ScriptedPlanner.predict
    monkeypatch.setattr(
        ScriptedPlanner, "predict", lambda self, obs, *a, **k: asked.append(obs.shape) or original(self, obs, *a, **k)
    )
    resumed = train.main(["--resume", str(run_dir), "--verbose", "0"])
    assert resumed.completed and resumed.model.num_timesteps == 80
    assert isinstance(resumed.model.anchor_demonstrator, ScriptedPlanner) and resumed.model.query_demonstrator
    # The anchor asked it about whole replay batches (the rollouts fly the learned actors).
    assert asked and all(shape[0] == resumed.model.batch_size for shape in asked)


@pytest.mark.parametrize(
    ("algo", "extra", "match"),
    [
        ("mappo", [], r"mappo \(MAPPO\) cannot warm-start"),
        ("ddpg", [], r"ddpg \(DDPG\) cannot warm-start"),
        (
            "maddpg",
            ["--env", "mpe2.simple_spread_v4:parallel_env", "--env-kwargs", "continuous_actions:True"],
            "urban_uav tasks only",
        ),
        ("maddpg", ["-i", "model.zip"], "cannot go with -i"),
        ("pemaddpg", ["--env", "urban_inspection_v1", "--demo-noise", "-0.1"], "--demo-noise must be >= 0"),
    ],
)
def test_warm_start_refuses_what_it_cannot_do(algo, extra, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        train.main(tiny_args(algo, tmp_path, 50, "--warm-start", "planner", *extra))
    assert not (tmp_path / algo).exists()


# --------------------------------------------------------------------------------------- evaluations
def test_validation_seeds_are_disjoint_from_training_and_evaluation_seeds():
    seeds = runs.validation_seeds(20)
    assert len(set(seeds)) == 20 and not set(seeds) & set(runs.EVAL_SEEDS)
    assert min(seeds) >= runs.MAX_TRAIN_SEED
    with pytest.raises(ValueError, match="Evaluation episodes"):
        runs.validation_seeds(0)


def test_each_evaluation_plays_one_episode_per_validation_seed(tmp_path):
    # No learning (learning_starts above the budget): every evaluation is of the same policy.
    result = train.main(
        tiny_args(
            "maddpg",
            tmp_path,
            100,
            "--eval-freq",
            "50",
            "--eval-episodes",
            "3",
            "-params",
            *OFF_POLICY,
            "learning_starts:1000",
        )
    )
    env_fn = registry.make_env_fn(DEFAULT_ENV, {"max_steps": 50})
    records = play_episodes(result.model, env_fn, runs.validation_seeds(3))
    evaluations = np.load(result.run_dir / "evaluations.npz")
    np.testing.assert_allclose(evaluations["results"][-1], [r["team_reward"] for r in records], rtol=1e-5)
    curve = read_csv(result.run_dir / "eval_metrics.csv")[-1]
    assert (
        float(curve["n_episodes"]) == 3
        and float(curve["end_timeout"])
        + float(curve["end_collision"])
        + float(curve["end_out_of_bounds"])
        + float(curve["end_success"])
        == 3
    )
    assert {"BVR", *END_COUNT_KEYS} <= set(curve)


@pytest.mark.parametrize("env_id", ["urban_inspection_v1", "urban_inspection_v2"])
def test_every_algorithm_trains_tasks_v1_and_v2_with_one_gamma(env_id):
    # A comparison on v1 (or v2) optimizes one objective: the same discount for every algorithm, from the
    # task's own entry (not the gamma 0.95 "default").
    gammas = {algo: resolve_hyperparams(algo, env_id)[0]["gamma"] for algo in registry.ALGOS}
    assert set(gammas.values()) == {0.99}, gammas
    sources = {resolve_hyperparams(algo, env_id)[1] for algo in registry.ALGOS}
    assert all(source.endswith(f"[{env_id}]") for source in sources)


def test_a_csv_started_with_other_columns_keeps_its_header(tmp_path):
    path = tmp_path / "episodes.csv"
    path.write_text("episode,timesteps,end_cause\n0,10,timeout\n")
    with pytest.warns(UserWarning, match=r"without the columns \['end_agents'\]"):
        writer = callbacks.CsvWriter(path, ["episode", "timesteps", "end_cause", "end_agents"])
    writer.write({"episode": 1, "timesteps": 20, "end_cause": "collision", "end_agents": "leader"})
    writer.close()
    with open(path, newline="") as file:
        rows = list(csv.reader(file))
    assert rows == [["episode", "timesteps", "end_cause"], ["0", "10", "timeout"], ["1", "20", "collision"]]
    fresh = callbacks.CsvWriter(tmp_path / "new.csv", ["a", "b"])
    fresh.write({"a": 1, "b": 2})
    fresh.close()
    assert (tmp_path / "new.csv").read_text().splitlines() == ["a,b", "1,2"]


def test_training_on_a_warm_started_model_with_i_keeps_its_anchor(tmp_path):
    warm = ["--warm-start", "planner", "--demo-transitions", "60", "--bc-steps", "2", "--critic-warmup-steps", "2"]
    first = train.main(tiny_args("maddpg", tmp_path, 20, "--env", "urban_inspection_v1", *warm, "--eval-freq", "-1"))
    model_file = first.run_dir / "urban_inspection_v1.zip"
    assert (first.run_dir / "demonstration_buffer.pkl").is_file()  # saved beside the model
    again = tiny_args(
        "maddpg", tmp_path, 10, "--env", "urban_inspection_v1", "--eval-freq", "-1", "-i", str(model_file)
    )
    more = train.main(again)
    assert more.model.anchor_active and more.model._anchor_weight() == 1.0
    np.testing.assert_array_equal(
        more.model.demonstration_buffer.actions, first.model.demonstration_buffer.actions
    )  # the same demonstrations
    (first.run_dir / "demonstration_buffer.pkl").unlink()
    with pytest.raises(FileNotFoundError, match="anchor is still on"):
        train.main(again)


def test_a_bad_env_is_one_line_and_status_2(tmp_path):
    root = Path(__file__).resolve().parents[1]
    result = subprocess.run(
        [sys.executable, str(root / "zoo" / "train.py"), "--env", "nope", "-f", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [result.stderr.strip()]  # one line, no traceback
    assert "Unknown env id 'nope'" in result.stderr and not any(tmp_path.iterdir())  # nothing written
