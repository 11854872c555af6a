"""zoo/evaluate.py: the paper's table for a saved run and for the scripted planner."""

import csv
import json

import pytest

import evaluate
import train
import zoo_utils

TINY = ["-n", "100", "--seed", "0", "--verbose", "0", "--eval-freq", "-1", "--eval-episodes", "1",
        "--env-kwargs", "max_steps:40"]  # fmt: skip
PARAMS = {"pemaddpg": ["buffer_size:500", "batch_size:16", "learning_starts:20", "policy_kwargs:dict(net_arch=[8])"],
          "mappo": ["n_steps:50", "batch_size:50", "n_epochs:1", "policy_kwargs:dict(net_arch=[8])"]}  # fmt: skip


def check_outputs(out: str, output_dir, n_episodes: int) -> dict:
    for metric in zoo_utils.METRIC_KEYS:
        assert metric in out
    result = json.loads((output_dir / "eval_metrics.json").read_text())
    assert {"aggregate", "episodes", "algo", "env", "n_episodes"} <= set(result)
    assert result["n_episodes"] == len(result["episodes"]) == n_episodes
    assert set(zoo_utils.METRIC_KEYS) <= set(result["aggregate"])
    # The fixed evaluation seeds, shared by every algorithm, disjoint from any training seed.
    assert [e["seed"] for e in result["episodes"]] == zoo_utils.EVAL_SEEDS[:n_episodes]
    with open(output_dir / "eval_episodes.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert len(rows) == n_episodes and {"team_reward", "end_cause", *zoo_utils.METRIC_KEYS} <= set(rows[0])
    return result


@pytest.mark.parametrize("algo", ["pemaddpg", "mappo"])  # a stacked and an agents-as-envs model
def test_saved_run(algo, tmp_path, capsys):
    run = train.main(["--algo", algo, "-f", str(tmp_path), *TINY, "-params", *PARAMS[algo]])
    capsys.readouterr()
    evaluate.main(["--algo", algo, "-f", str(tmp_path), "-n", "2", "--render", "1"])
    result = check_outputs(capsys.readouterr().out, run.run_dir, 2)
    # The run's env settings are reused: episodes last at most max_steps 40.
    assert result["env_kwargs"] == {"max_steps": 40}
    assert all(e["length"] <= 40 for e in result["episodes"])
    assert len(list(run.run_dir.glob("episode_000_seed_*.png"))) == 1
    assert {f"return_{a}" for a in ("leader", "follower_0", "follower_1")} <= set(result["episodes"][0])


def test_scripted_planner_needs_no_run(tmp_path, capsys):
    evaluate.main(["--algo", "scripted", "-f", str(tmp_path), "-n", "2", "--env-kwargs", "max_steps:60"])
    check_outputs(capsys.readouterr().out, tmp_path / "scripted" / "urban_inspection_v0_eval", 2)


def test_missing_run_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="No run of maddpg"):
        evaluate.main(["--algo", "maddpg", "-f", str(tmp_path)])
