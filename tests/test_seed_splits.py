"""The seed blocks (zoo/pemaddpg_zoo/seeds.py) and ``evaluate.py --split``: training, validation, development
and test seeds never meet, the development seeds are the 100 that every result so far was read on, and every
use of the test seeds is logged."""

import csv
import json
from itertools import combinations

import pytest

from pemaddpg_zoo import evaluate, registry, runs, seeds, train
from pemaddpg_zoo.seeds import SEED_SPLITS, SeedBlock, SeedSplits

PLANNER = ["--algo", "scripted", "--env-kwargs", "max_steps:30"]


def test_the_blocks_are_disjoint():
    assert SEED_SPLITS.names == ["train", "validation", "dev", "test"]
    for first, second in combinations(SEED_SPLITS, 2):
        assert first.stop <= second.start or second.stop <= first.start, (first, second)
    every_seed = [seed for block in SEED_SPLITS for seed in range(block.start, block.stop)]
    assert len(set(every_seed)) == len(every_seed)
    # The blocks the training and evaluation code reads are these.
    assert runs.MAX_TRAIN_SEED == SEED_SPLITS["train"].stop == 100_000 and SEED_SPLITS["train"].start == 0
    assert runs.validation_seeds(3) == [500_000, 500_001, 500_002] == SEED_SPLITS.seeds("validation", 3)
    assert runs.VALIDATION_SEED == 500_000
    # Overlapping blocks are refused when the splits are built.
    with pytest.raises(ValueError, match="overlap"):
        SeedSplits((SeedBlock("a", 0, 10, ""), SeedBlock("b", 20, 5, ""), SeedBlock("c", 9, 2, "")))


def test_dev_is_the_historical_evaluation_block_and_test_is_new():
    historical = list(range(1_000_000, 1_000_100))
    assert SEED_SPLITS.seeds("dev", 100) == historical == runs.EVAL_SEEDS
    assert SEED_SPLITS.seeds("dev", 5) == historical[:5]
    assert SEED_SPLITS.seeds("test", 200) == list(range(9_000_000, 9_000_200))
    assert evaluate.parse_args([]).split == "dev"  # every existing command keeps its seeds


def test_an_unknown_split_or_too_many_episodes_is_a_clear_error(tmp_path, capsys):
    with pytest.raises(ValueError, match=r"Unknown seed split 'holdout': one of train, validation, dev, test"):
        SEED_SPLITS.seeds("holdout", 1)
    with pytest.raises(ValueError, match=r"on the test seeds must be in \[1, 200\].*got 201"):
        SEED_SPLITS.seeds("test", 201)
    with pytest.raises(ValueError, match=r"on the dev seeds must be in \[1, 100\].*got 0"):
        SEED_SPLITS.seeds("dev", 0)
    with pytest.raises(ValueError, match="Unknown evaluation split 'train'"):
        seeds.evaluation_block("train")  # a block, but not one to read a result on
    with pytest.raises(SystemExit):
        evaluate.parse_args(["--split", "holdout"])
    assert "invalid choice: 'holdout'" in capsys.readouterr().err
    with pytest.raises(ValueError, match=r"-n must be in \[1, 100\] \(the dev seeds 1000000-1000099\), got 101"):
        evaluate.main([*PLANNER, "-f", str(tmp_path), "-n", "101"])
    assert not (tmp_path / "scripted").exists()


def test_the_output_files_name_the_split_and_its_seeds(tmp_path, capsys):
    out = tmp_path / "validation"
    result = evaluate.main([*PLANNER, "--split", "validation", "-n", "2", "--output-dir", str(out)])
    assert "validation seeds 500000-500001:" in capsys.readouterr().out
    saved = json.loads((out / "eval_metrics.json").read_text())
    assert saved["split"] == result["split"] == "validation" and saved["seeds"] == [500_000, 500_001]
    with open(out / "eval_episodes.csv", newline="") as file:
        rows = list(csv.DictReader(file))
    assert [(row["split"], int(row["seed"])) for row in rows] == [("validation", 500_000), ("validation", 500_001)]
    assert not (out / evaluate.TEST_USES_FILE).exists()  # only the test split is logged
    # The default: the development seeds, as every evaluation so far.
    default = evaluate.main([*PLANNER, "-n", "2", "--output-dir", str(tmp_path / "dev")])
    assert default["split"] == "dev" and default["seeds"] == [1_000_000, 1_000_001]
    assert "dev seeds 1000000-1000001:" in capsys.readouterr().out
    assert not (tmp_path / "dev" / evaluate.TEST_USES_FILE).exists()


def test_every_use_of_the_test_split_is_logged(tmp_path, capsys):
    out = tmp_path / "final"
    test_split = [*PLANNER, "--split", "test", "--output-dir", str(out)]
    result = evaluate.main([*test_split, "-n", "2"])
    assert "test seeds 9000000-9000001:" in capsys.readouterr().out
    assert result["seeds"] == [9_000_000, 9_000_001] and result["split"] == "test"
    evaluate.main([*test_split, "-n", "1"])
    lines = [json.loads(line) for line in (out / evaluate.TEST_USES_FILE).read_text().splitlines()]
    assert [line["n_episodes"] for line in lines] == [2, 1]  # appended, not overwritten
    first = lines[0]
    assert first["split"] == "test" and first["seeds"] == [9_000_000, 9_000_001]
    assert first["model"] == "scripted" and first["algo"] == "scripted" and first["env"] == registry.DEFAULT_ENV
    assert first["output_dir"] == str(out) and first["args"]["split"] == "test" and first["command"]
    assert first["git_commit"] == runs.git_commit()["git_commit"] and "time" in first


@pytest.mark.slow
def test_a_trained_run_logs_its_test_uses_in_its_run_folder(tmp_path, capsys):
    run = train.main(
        [
            "--algo",
            "pemaddpg",
            "-f",
            str(tmp_path),
            "-n",
            "30",
            "--seed",
            "0",
            "--verbose",
            "0",
            "--eval-freq",
            "-1",
            "--env-kwargs",
            "max_steps:30",
            "-params",
            "buffer_size:500",
            "learning_starts:100",
            "policy_kwargs:dict(net_arch=[8])",
        ]
    )
    capsys.readouterr()
    # Written elsewhere, logged in the run folder: all the uses of a run's test seeds are in one place.
    elsewhere = tmp_path / "test_eval"
    test_split = ["--algo", "pemaddpg", "--run-dir", str(run.run_dir), "--split", "test", "-n", "1"]
    evaluate.main([*test_split, "--output-dir", str(elsewhere)])
    (line,) = (run.run_dir / evaluate.TEST_USES_FILE).read_text().splitlines()
    record = json.loads(line)
    assert record["model"] == str(run.run_dir / f"{registry.DEFAULT_ENV}.zip")
    assert record["output_dir"] == str(elsewhere) and not (elsewhere / evaluate.TEST_USES_FILE).exists()
