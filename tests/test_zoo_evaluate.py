"""zoo/evaluate.py: the paper's table for a saved run and for the scripted planner."""

import csv
import io
import json
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.save_util import load_from_zip_file

from pemaddpg_zoo import episodes, evaluate, export_policy, model_files, registry, runs, snapshots, train
from pemaddpg_zoo.episodes import paired_differences

TINY = [
    "-n",
    "100",
    "--seed",
    "0",
    "--verbose",
    "0",
    "--eval-freq",
    "-1",
    "--eval-episodes",
    "1",
    "--env-kwargs",
    "max_steps:40",
]
PARAMS = {
    "pemaddpg": ["buffer_size:500", "batch_size:16", "learning_starts:20", "policy_kwargs:dict(net_arch=[8])"],
    "mappo": ["n_steps:50", "batch_size:50", "n_epochs:1", "policy_kwargs:dict(net_arch=[8])"],
}


def check_outputs(out: str, output_dir, n_episodes: int, suffix: str = "") -> dict:
    for metric in episodes.METRIC_KEYS:
        assert metric in out
    # Every file written is named on its own line.
    for name in (f"eval_metrics{suffix}.json", f"eval_episodes{suffix}.csv"):
        assert re.search(rf"^(wrote|overwrote) {re.escape(str(output_dir / name))}$", out, re.M), out
    result = json.loads((output_dir / f"eval_metrics{suffix}.json").read_text())
    assert {"aggregate", "episodes", "algo", "env", "n_episodes"} <= set(result)
    assert result["n_episodes"] == len(result["episodes"]) == n_episodes
    assert set(episodes.METRIC_KEYS) <= set(result["aggregate"])
    # The fixed evaluation seeds (the dev block by default), shared by every algorithm, disjoint from any training seed.
    assert [e["seed"] for e in result["episodes"]] == runs.EVAL_SEEDS[:n_episodes] and result["split"] == "dev"
    with open(output_dir / f"eval_episodes{suffix}.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert len(rows) == n_episodes and {"team_reward", "end_cause", *episodes.METRIC_KEYS} <= set(rows[0])
    return result


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["pemaddpg", "mappo"])  # a stacked and an agents-as-envs model
def test_saved_run(algo, tmp_path, capsys):
    run = train.main(["--algo", algo, "-f", str(tmp_path), *TINY, "-params", *PARAMS[algo]])
    capsys.readouterr()
    evaluate.main(["--algo", algo, "-f", str(tmp_path), "-n", "2"])
    result = check_outputs(capsys.readouterr().out, run.run_dir, 2)  # in the run folder, the run's own record
    # The run's env settings are reused: episodes last at most max_steps 40.
    assert result["env_kwargs"] == {"max_steps": 40}
    assert all(e["length"] <= 40 for e in result["episodes"])
    # A render run writes its own results beside them, not over them, and names its PNG.
    before = (run.run_dir / "eval_metrics.json").read_text()
    evaluate.main(["--algo", algo, "-f", str(tmp_path), "-n", "1", "--render", "1"])
    out = capsys.readouterr().out
    check_outputs(out, run.run_dir, 1, suffix=evaluate.RENDER_SUFFIX)
    assert (run.run_dir / "eval_metrics.json").read_text() == before and "overwrote" not in out
    (png,) = run.run_dir.glob("episode_000_seed_*.png")
    assert f"wrote {png}\n" in out
    assert {f"return_{a}" for a in ("leader", "follower_0", "follower_1")} <= set(result["episodes"][0])


def test_scripted_planner_needs_no_run(tmp_path, capsys):
    planner = ["--algo", "scripted", "-f", str(tmp_path), "-n", "2", "--env-kwargs", "max_steps:60"]
    evaluate.main(planner)
    out = capsys.readouterr().out
    output_dir = tmp_path / "scripted" / f"{registry.DEFAULT_ENV}_eval"
    check_outputs(out, output_dir, 2)
    assert "overwrote" not in out and not capsys.readouterr().err  # no progress bar off a terminal without -P
    # A second evaluation into the same folder says which files it overwrote.
    again = evaluate.main(planner)
    out = capsys.readouterr().out
    for name in ("eval_metrics.json", "eval_episodes.csv"):
        assert f"overwrote {output_dir / name}\n" in out
    assert again["written"] == [output_dir / "eval_metrics.json", output_dir / "eval_episodes.csv"]


def test_progress_bar_over_the_episodes_plays_the_same_episodes(tmp_path, capsys):
    planner = ["--algo", "scripted", "-n", "3", "--env-kwargs", "max_steps:30"]
    quiet = evaluate.main([*planner, "--output-dir", str(tmp_path / "quiet")])
    capsys.readouterr()
    shown = evaluate.main([*planner, "-P", "--output-dir", str(tmp_path / "shown")])
    err = capsys.readouterr().err
    assert "3/3" in err and "episode" in err  # tqdm's bar, on stderr
    assert shown["episodes"] == quiet["episodes"] and shown["seeds"] == quiet["seeds"] == runs.EVAL_SEEDS[:3]
    assert evaluate.parse_args(["--progress"]).progress and not evaluate.parse_args([]).progress


def test_a_model_file_is_evaluated_under_logs_not_beside_it(tmp_path, monkeypatch, capsys):
    run = train.main(["--algo", "pemaddpg", "-f", str(tmp_path / "runs"), *TINY, "-params", *PARAMS["pemaddpg"]])
    policies = tmp_path / "results" / "policies"
    exported = ["--algo", "pemaddpg", "--run-dir", str(run.run_dir), "-o", str(policies / "p.policy.zip")]
    path = export_policy.main(exported)
    beside = sorted(policies.iterdir())
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    capsys.readouterr()
    result = evaluate.main(["--model", str(path), "-n", "2"])
    out = capsys.readouterr().out
    default = Path("logs") / "evaluations" / "p.policy"
    assert result["output_dir"] == default == evaluate.model_output_dir("logs", path)
    check_outputs(out, default, 2)
    assert sorted(policies.iterdir()) == beside  # nothing next to the model
    assert sorted(p.relative_to(cwd) for p in cwd.rglob("*") if p.is_file()) == sorted(result["written"])
    # A render run keeps the 100-episode (here 2) results and writes its own.
    before = (default / "eval_metrics.json").read_text()
    evaluate.main(["--model", str(path), "-n", "1", "--render", "1"])
    check_outputs(capsys.readouterr().out, default, 1, suffix=evaluate.RENDER_SUFFIX)
    assert (default / "eval_metrics.json").read_text() == before and len(list(default.glob("*.png"))) == 1
    # --output-dir takes every file, the renders too; the test-split log as well, without a run folder.
    chosen = tmp_path / "chosen"
    evaluate.main(["--model", str(path), "-n", "1", "--render", "1", "--split", "test", "--output-dir", str(chosen)])
    out = capsys.readouterr().out
    assert {p.name for p in chosen.iterdir()} == {
        "eval_metrics.json",
        "eval_episodes.csv",
        evaluate.TEST_USES_FILE,
        f"episode_000_seed_{9_000_000}.png",
    }
    assert f"appended to {chosen / evaluate.TEST_USES_FILE}\n" in out
    assert sorted(policies.iterdir()) == beside
    # An ONNX file's evaluation has its own folder under logs/, never ./<name>/.
    assert evaluate.model_output_dir("logs", "out/team.onnx", onnx=True) == Path("logs/evaluations/onnx_team")


def test_missing_run_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="No run of maddpg"):
        evaluate.main(["--algo", "maddpg", "-f", str(tmp_path)])


def test_load_checkpoint_evaluates_the_snapshot_at_those_steps(tmp_path, capsys):
    run = train.main(
        ["--algo", "pemaddpg", "-f", str(tmp_path), *TINY, "--save-freq", "50", "-params", *PARAMS["pemaddpg"]]
    )
    args = evaluate.parse_args(["--algo", "pemaddpg", "-f", str(tmp_path), "--load-checkpoint", "50"])
    assert runs.load_trained_run(args).model.num_timesteps == 50  # not the final model's 100
    result = evaluate.main(
        [
            "--algo",
            "pemaddpg",
            "-f",
            str(tmp_path),
            "-n",
            "1",
            "--load-checkpoint",
            "50",
            "--output-dir",
            str(tmp_path / "at_50"),
        ]
    )
    assert result["model"] == "rl_model_50_steps.zip" and (tmp_path / "at_50" / "eval_metrics.json").is_file()
    with pytest.raises(FileNotFoundError, match=r"its snapshots: \[50, 100\]"):
        evaluate.main(["--algo", "pemaddpg", "--run-dir", str(run.run_dir), "--load-checkpoint", "70"])
    with pytest.raises(ValueError, match="pass one of them"):
        evaluate.main(["--algo", "pemaddpg", "--run-dir", str(run.run_dir), "--load-checkpoint", "50", "--load-best"])


def test_select_checkpoint_evaluates_the_snapshot_at_the_best_validation_mcr(tmp_path, capsys):
    run = train.main(
        [
            "--algo",
            "pemaddpg",
            "-f",
            str(tmp_path),
            *TINY,
            "--eval-freq",
            "25",
            "--save-freq",
            "25",
            "-params",
            *PARAMS["pemaddpg"],
        ]
    )
    path = run.run_dir / "eval_metrics.csv"
    with open(path, newline="") as file:
        rows = list(csv.DictReader(file))
    assert [int(row["timesteps"]) for row in rows] == [25, 50, 75, 100]
    # Validation results to select on: 50 and 75 tie on MCR, 50 has the higher mean reward; the evaluation at
    # 60 has the best MCR but no snapshot to load.
    for row, mcr, reward in zip(rows, (50, 100, 100, 0), (-1.0, -2.0, -3.0, 5.0)):
        row.update(MCR=mcr, mean_reward=reward)
    rows.insert(2, {**rows[1], "timesteps": 60, "MCR": 100, "mean_reward": 9.0})
    with open(path, "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)

    result = evaluate.main(
        [
            "--algo",
            "pemaddpg",
            "-f",
            str(tmp_path),
            "-n",
            "1",
            "--select-checkpoint",
            "MCR",
            "--output-dir",
            str(tmp_path / "selected"),
        ]
    )
    assert "Selected the snapshot at 50 steps" in capsys.readouterr().out
    assert result["model"] == "rl_model_50_steps.zip"
    assert result["selected"] == {"steps": 50, "metric": "MCR", "value": 100.0, "mean_reward": -2.0, "n_candidates": 4}
    args = evaluate.parse_args(["--algo", "pemaddpg", "--run-dir", str(run.run_dir), "--select-checkpoint", "MCR"])
    assert runs.load_trained_run(args).model.num_timesteps == 50
    # The best mean reward among the snapshots (the highest value of 100 steps) is another metric's choice.
    assert snapshots.select_checkpoint(run.run_dir, "mean_reward").steps == 100
    with pytest.raises(ValueError, match="drop --load-best and --load-checkpoint"):
        evaluate.main(
            ["--algo", "pemaddpg", "--run-dir", str(run.run_dir), "--select-checkpoint", "MCR", "--load-best"]
        )
    for snapshot in run.run_dir.glob("rl_model_*_steps.zip"):
        snapshot.unlink()
    with pytest.raises(FileNotFoundError, match=r"at steps \[25, 50, 60, 75, 100\]\) has a model snapshot.*save-freq"):
        evaluate.main(["--algo", "pemaddpg", "--run-dir", str(run.run_dir), "--select-checkpoint", "MCR"])


@pytest.mark.parametrize("algo", ["pemaddpg", "mappo"])
def test_an_older_policy_only_zip_still_reproduces_the_full_model(algo, tmp_path, capsys):
    # The format before policy files (tests/test_policy_files.py): committed zips of it must keep loading.
    run = train.main(["--algo", algo, "-f", str(tmp_path), *TINY, "-params", *PARAMS[algo]])
    info = {"algo": algo, "env": registry.DEFAULT_ENV, "env_kwargs": {"max_steps": 40}, "label": "best of 3 seeds"}
    path = export_policy.export_policy(run.model, tmp_path / "policy.zip", info)
    full_zip = run.run_dir / f"{registry.DEFAULT_ENV}.zip"
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
    assert not [name for name in names if "optimizer" in name] and "policy.pth" in names
    assert path.stat().st_size < full_zip.stat().st_size
    # SB3's own load expects every network and the optimizers' state; the zoo's loader does without them.
    with pytest.raises((KeyError, RuntimeError), match="optimizer|Missing key"):
        registry.get_algo(algo).cls.load(path)
    assert load_from_zip_file(path)[1].keys() == {"policy"} | {
        k for k in load_from_zip_file(full_zip)[1] if "optimizer" not in k
    }
    policy, full = runs.load_model_file(path, algo), runs.load_model_file(full_zip, algo)
    obs = np.random.default_rng(0).uniform(-1, 1, (5, *full.observation_space.shape)).astype(np.float32)
    np.testing.assert_array_equal(policy.predict(obs, deterministic=True)[0], full.predict(obs, deterministic=True)[0])
    played, env_fn, info = runs.load_policy_zip(path)  # the zip names its algo and env: nothing to pass
    assert info["algo"] == algo and env_fn().unwrapped.config.max_steps == 40
    np.testing.assert_array_equal(played.predict(obs, deterministic=True)[0], full.predict(obs, deterministic=True)[0])
    with pytest.raises(ValueError, match="not a policy-only zip"):
        runs.load_policy_zip(full_zip)
    # Without the target networks (training reads them alone); loading copies the online networks into them.
    weights = load_from_zip_file(path)[1]["policy"]
    targets = model_files.target_network_names(full.policy.state_dict())
    assert bool(targets) == (algo == "pemaddpg") and not model_files.target_network_names(weights)  # MAPPO: none
    for name in targets:
        target, online = getattr(policy.policy, name).state_dict(), getattr(policy.policy, name[: -len("_target")])
        assert all(th.equal(value, online.state_dict()[key]) for key, value in target.items())
    # A zip that lacks any other weight is refused, not loaded with that weight left at its random initialisation.
    lost_key = sorted(weights)[0]
    damaged = tmp_path / "damaged.zip"
    with zipfile.ZipFile(path) as source, zipfile.ZipFile(damaged, "w") as target:
        for item in source.infolist():
            if item.filename == "policy.pth":
                buffer = io.BytesIO()
                th.save({key: value for key, value in weights.items() if key != lost_key}, buffer)
                target.writestr(item, buffer.getvalue())
            else:
                target.writestr(item, source.read(item.filename))
    with pytest.raises(ValueError, match=rf"lacks the policy weights \['{re.escape(lost_key)}'\]"):
        runs.load_model_file(damaged, algo)

    capsys.readouterr()
    exported = evaluate.main(["--model", str(path), "-f", str(tmp_path), "-n", "3"])  # algo, env, settings: the zip's
    original = evaluate.main(["--algo", algo, "--run-dir", str(run.run_dir), "-n", "3"])
    assert exported["episodes"] == original["episodes"] and exported["env_kwargs"] == {"max_steps": 40}
    for metric in ("MCR", "OAR", "FKR"):
        assert exported["aggregate"][metric] == original["aggregate"][metric]


def test_a_run_is_flown_on_the_env_it_trained_on(tmp_path, capsys):
    # A v2 run named by its folder: its snapshots (and the zip exported from it) carry no env in their names.
    run = train.main(
        [
            "--algo",
            "pemaddpg",
            "--env",
            "urban_inspection_v2",
            "-f",
            str(tmp_path),
            *TINY,
            "--save-freq",
            "50",
            "-params",
            *PARAMS["pemaddpg"],
        ]
    )
    at_50 = ["--run-dir", str(run.run_dir), "--load-checkpoint", "50", "-n", "1"]
    result = evaluate.main(["--algo", "pemaddpg", *at_50])  # no --env: the run's, not evaluate's default v0
    assert result["env"] == "urban_inspection_v2"
    with pytest.raises(ValueError, match="trained on urban_inspection_v2, not --env urban_inspection_v1"):
        evaluate.main(["--algo", "pemaddpg", "--env", "urban_inspection_v1", *at_50])
    with pytest.raises(ValueError, match="trained by pemaddpg, not --algo maddpg: pass --algo pemaddpg"):
        evaluate.main(["--algo", "maddpg", *at_50])
    path = export_policy.main(["--algo", "pemaddpg", "--run-dir", str(run.run_dir), "-o", str(tmp_path / "p.zip")])
    assert runs.read_policy_only_info(path)["env"] == "urban_inspection_v2"  # not export's default v1
    assert evaluate.main(["--model", str(path), "-f", str(tmp_path), "-n", "1"])["env"] == "urban_inspection_v2"
    with pytest.raises(ValueError, match="p.zip was trained on urban_inspection_v2"):
        evaluate.main(["--model", str(path), "--env", "urban_inspection_v1", "-n", "1"])


def test_paired_with_the_planner_and_end_causes(tmp_path, capsys):
    train.main(["--algo", "pemaddpg", "-f", str(tmp_path), *TINY, "-params", *PARAMS["pemaddpg"]])
    capsys.readouterr()
    result = evaluate.main(["--algo", "pemaddpg", "-f", str(tmp_path), "-n", "2", "--paired-with", "planner"])
    out = capsys.readouterr().out
    assert "BVR (boundary violation rate, %)" in out and "end causes (episodes)" in out
    assert "paired vs the planner" in out
    assert result["paired"]["reference"] == "planner" and "dFT" in result["paired"]
    saved = json.loads((result["output_dir"] / "eval_metrics.json").read_text())
    assert saved["paired"]["n_common"] == result["paired"]["n_common"]
    counts = saved["aggregate"]
    assert sum(counts[f"end_{cause}"] for cause in ("success", "collision", "out_of_bounds", "timeout")) == 2
    assert {e["end_detail"] for e in saved["episodes"]} <= {"", "building", "uav", "floor", "ceiling", "wall"}


def test_paired_differences_use_only_the_seeds_where_both_succeed():
    def episode(seed, mcr, ft):
        return {"seed": seed, "MCR": mcr, "FT": ft, "FD": 10.0 * ft, "EP": 1.0}

    model = [episode(1, 1.0, 100), episode(2, 1.0, 50), episode(3, 0.0, 1000), episode(4, 1.0, 80)]
    planner = [episode(1, 1.0, 150), episode(2, 0.0, 1000), episode(3, 1.0, 300), episode(4, 1.0, 100)]
    paired = paired_differences(model, planner)
    assert paired["n_common"] == 2  # seeds 1 and 4
    assert paired["dFT"] == pytest.approx(((100 - 150) + (80 - 100)) / 2)
    assert paired["FT_ref"] == pytest.approx(125.0) and paired["dFD"] == pytest.approx(-350.0)
    assert paired_differences(model[2:3], planner)["n_common"] == 0


def test_scripted_planner_on_task_v1(tmp_path, capsys):
    evaluate.main(
        [
            "--algo",
            "scripted",
            "--env",
            "urban_inspection_v1",
            "-f",
            str(tmp_path),
            "-n",
            "1",
            "--env-kwargs",
            "max_steps:30",
        ]
    )
    check_outputs(capsys.readouterr().out, tmp_path / "scripted" / "urban_inspection_v1_eval", 1)


def test_the_end_causes_name_who_failed():
    records = [
        {
            "MCR": 0.0,
            "OAR": 0.0,
            "FKR": 0.0,
            "FT": 9.0,
            "FD": 1.0,
            "EP": 1.0,
            "end_cause": "collision",
            "end_detail": "building",
            "end_agents": "follower_1",
        },
        {
            "MCR": 0.0,
            "OAR": 0.0,
            "FKR": 0.0,
            "FT": 9.0,
            "FD": 1.0,
            "EP": 1.0,
            "end_cause": "collision",
            "end_detail": "uav",
            "end_agents": "leader follower_1",
        },
        {
            "MCR": 1.0,
            "OAR": 1.0,
            "FKR": 0.0,
            "FT": 9.0,
            "FD": 1.0,
            "EP": 1.0,
            "end_cause": "success",
            "end_detail": "",
            "end_agents": "",
        },
    ]
    agg = episodes.summarize_episodes(records)
    assert {k: v for k, v in agg.items() if k.startswith("failed_")} == {"failed_follower_1": 2.0, "failed_leader": 1.0}
    line = episodes.format_end_causes(agg)
    assert line.startswith("success 1,") and line.endswith("; failed: follower_1 2, leader 1")
    # Records written before end_agents existed summarize as before, without the "failed" part.
    old = [{k: v for k, v in e.items() if k != "end_agents"} for e in records]
    assert "failed" not in episodes.format_end_causes(episodes.summarize_episodes(old))
