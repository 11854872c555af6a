"""``zoo/paper/sensitivity.py``: the one-at-a-time grid as one GridSampler study, duplicates, resumption,
importances."""

from __future__ import annotations

import csv

import optuna
import pytest
from optuna.distributions import CategoricalDistribution
from optuna.trial import TrialState, create_trial

import sensitivity
import sensitivity_results
from pemaddpg_zoo import optuna_storage
from pemaddpg_zoo.hyperparams import resolve_hyperparams

PROBE = "sb3_pemaddpg.common.probe_envs:TargetActionProbe"
optuna.logging.set_verbosity(optuna.logging.WARNING)


def argv(tmp_path, *extra: str) -> list[str]:
    return [
        "--algo",
        "maddpg",
        "--env",
        PROBE,
        "-n",
        "150",
        "--seeds",
        "0",
        "1",
        "--params",
        "learning_rate",
        "batch_size",
        "--values",
        "learning_rate=1e-4,1e-3",
        "batch_size=32,64",
        "--eval-episodes",
        "2",
        "--output",
        str(tmp_path / "out"),
        "-f",
        str(tmp_path),
        "--study-name",
        "s",
        "--verbose",
        "0",
        "-params",
        "policy_kwargs:dict(net_arch=[16])",
        "batch_size:32",
        *extra,
    ]


def load(tmp_path, name: str = "s") -> optuna.Study:
    return optuna.load_study(study_name=name, storage=optuna_storage.default_storage_url(str(tmp_path)))


def test_points_share_the_default_and_keep_the_noise_order():
    base = {"learning_rate": 1e-4, "noise_sigma": 0.2, "noise_sigma_min": 0.02, "noise_sigma_max": 0.5}
    points = sensitivity.build_points(base, {"learning_rate": [3e-5, 1e-4, 3e-4], "noise_sigma": [0.1, 0.2]})
    assert points == ["default", "learning_rate=3e-05", "learning_rate=0.0003", "noise_sigma=0.1"]
    assert [sensitivity_results.parse_point(p) for p in points[1:]] == [
        {"learning_rate": 3e-5},
        {"learning_rate": 3e-4},
        {"noise_sigma": 0.1},
    ]
    with pytest.raises(ValueError, match="noise_sigma_min < noise_sigma < noise_sigma_max"):
        sensitivity.build_points(base, {"noise_sigma": [0.2, 0.6]})
    with pytest.raises(ValueError, match="must contain its default"):
        sensitivity.build_points(base, {"learning_rate": [3e-5, 3e-4]})
    # The default grids themselves keep the order around the YAML's defaults.
    yaml_defaults = {
        "noise_sigma": 0.2,
        "noise_sigma_min": 0.02,
        "noise_sigma_max": 0.5,
        "noise_sigma_step": 0.02,
        "learning_rate": 1e-4,
        "critic_learning_rate": 2e-4,
        "batch_size": 128,
        "tau": 0.005,
        "gamma": 0.95,
    }
    assert len(sensitivity.build_points(yaml_defaults, sensitivity.DEFAULT_GRIDS)) == 1 + 2 * 9


def test_the_default_task_is_v2_and_the_default_grids_hold_its_settings():
    args = sensitivity.parse_args([])
    assert args.env == "urban_inspection_v2"
    base, _ = resolve_hyperparams(args.algo, args.env)
    assert base["gamma"] == 0.99  # v2's entry, not v0's
    assert len(sensitivity.build_points(base, sensitivity.DEFAULT_GRIDS)) == 1 + 2 * 9


def test_bad_values_fail_before_any_trial(tmp_path):
    with pytest.raises(ValueError, match="--values tau: not among --params"):
        sensitivity.main(argv(tmp_path, "--values", "tau=0.01,0.005"))
    with pytest.raises(SystemExit):  # argparse: not a sensitivity parameter
        sensitivity.main(argv(tmp_path, "--params", "learning_rat"))
    assert not (tmp_path / "study.db").exists()


@pytest.mark.slow
def test_grid_runs_as_one_study_writes_its_outputs_and_a_rerun_adds_nothing(tmp_path):
    result = sensitivity.main(argv(tmp_path, "--importance-trials", "4"))
    study = load(tmp_path)
    trials = study.get_trials()
    cells = {(t.params["point"], t.params["seed"]) for t in trials}
    points = ["default", "learning_rate=0.001", "batch_size=64"]
    assert cells == {(p, s) for p in points for s in (0, 1)} and len(trials) == 6
    assert all(t.state == TrialState.COMPLETE for t in trials)
    # The point's value reached the model: it is in the recorded hyperparameters.
    lr = [t for t in trials if t.params["point"] == "learning_rate=0.001"][0]
    assert lr.user_attrs["hyperparams"]["learning_rate"] == 1e-3
    assert lr.user_attrs["hyperparams"]["batch_size"] == 32

    out = tmp_path / "out"
    rows = list(csv.DictReader(open(out / "table.csv")))
    assert [(r["parameter"], float(r["value"]), r["n_seeds"]) for r in rows] == [
        ("learning_rate", 1e-4, "2"),
        ("learning_rate", 1e-3, "2"),
        ("batch_size", 32, "2"),
        ("batch_size", 64, "2"),
    ]
    # Both curves go through the shared default point.
    assert rows[0]["mean"] == rows[2]["mean"] and rows[0]["default"] == rows[2]["default"] == "True"
    for name in ("report.md", "learning_rate.png", "batch_size.png", "importance.png", "importance.csv"):
        assert (out / name).stat().st_size > 0, name
    report = (out / "report.md").read_text()
    assert "150 environment steps per run" in report and "0 cell(s) missing" in report

    # Importances come from a separate study sampling every parameter in each trial.
    importance = load(tmp_path, "s_importance").get_trials()
    assert len(importance) == 4 and all(set(t.params) == {"learning_rate", "batch_size"} for t in importance)
    assert sum(v for _, v in result["importances"]) == pytest.approx(1.0)

    sensitivity.main(argv(tmp_path, "--importance-trials", "4"))
    assert len(load(tmp_path).trials) == 6 and len(load(tmp_path, "s_importance").trials) == 4


@pytest.mark.slow
def test_duplicate_cells_are_merged(tmp_path):
    sensitivity.main(argv(tmp_path))
    study = load(tmp_path)
    first = [t for t in study.trials if t.params == {"point": "default", "seed": 0}][0]
    # What two workers drawing the same cell leave behind: a second complete trial of that cell.
    distributions = {"point": first.distributions["point"], "seed": first.distributions["seed"]}
    study.add_trial(create_trial(params=first.params, distributions=distributions, value=999.0))
    result = sensitivity.main(argv(tmp_path, "--report-only"))
    assert result["cells"][("default", 0)].value == first.value
    assert result["cells"][("default", 0)].duplicates == 1
    assert "1 duplicate trial(s) merged" in (tmp_path / "out" / "report.md").read_text()

    # A worker that draws a finished cell returns its value without training.
    study.enqueue_trial({"point": "default", "seed": 0})

    def must_not_train(trial):
        raise AssertionError("trained a finished cell")

    points = list(distributions["point"].choices)
    study.optimize(sensitivity._merging(study, must_not_train, points, [0, 1]), n_trials=1)
    last = study.trials[-1]
    assert last.state == TrialState.COMPLETE and last.user_attrs["duplicate_of"] == first.number


@pytest.mark.slow
def test_a_failed_cell_is_recorded_and_rerun_on_resume(tmp_path, monkeypatch):
    setup = sensitivity._grid_setup

    def failing_setup(base, points, seeds):
        inner = setup(base, points, seeds)

        def run(trial):
            hyperparams, seed = inner(trial)
            if trial.params["point"] == "batch_size=64" and seed == 1:
                raise RuntimeError("boom")
            return hyperparams, seed

        return run

    monkeypatch.setattr(sensitivity, "_grid_setup", failing_setup)
    result = sensitivity.main(argv(tmp_path))
    assert result["missing"] == [("batch_size=64", 1)]
    assert "1 cell(s) missing" in (tmp_path / "out" / "report.md").read_text()
    monkeypatch.undo()

    result = sensitivity.main(argv(tmp_path))  # resume: the failed cell only
    assert result["missing"] == []
    states = [t.state for t in load(tmp_path).trials]
    assert states.count(TrialState.FAIL) == 1 and states.count(TrialState.COMPLETE) == 6


@pytest.mark.slow
def test_an_interrupt_writes_the_report_of_the_cells_done_then_stops(tmp_path, monkeypatch):
    # Ctrl-C or SIGTERM (stop_on_sigterm) mid-grid: the report of the finished cells, then exit 130.
    setup = sensitivity._grid_setup

    def interrupted_setup(base, points, seeds):
        inner = setup(base, points, seeds)

        def run(trial):
            if trial.number == 2:
                raise KeyboardInterrupt
            return inner(trial)

        return run

    monkeypatch.setattr(sensitivity, "_grid_setup", interrupted_setup)
    with pytest.raises(KeyboardInterrupt):
        sensitivity.main(argv(tmp_path, "--importance-trials", "4"))
    assert "4 cell(s) missing" in (tmp_path / "out" / "report.md").read_text()
    assert not (tmp_path / "out" / "importances.csv").exists()  # the importance search never started


@pytest.mark.slow
def test_grid_distribution_is_categorical_over_points(tmp_path):
    sensitivity.main(argv(tmp_path, "--seeds", "3"))
    trial = load(tmp_path).trials[0]
    assert isinstance(trial.distributions["point"], CategoricalDistribution)
    assert trial.distributions["seed"].choices == (3,)
