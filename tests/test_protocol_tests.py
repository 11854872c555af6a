"""The pre-registered comparisons (zoo/paper/protocol_tests.py) on summaries whose answer is known."""

from __future__ import annotations

import json

import pytest

from protocol_tests import COMPARISONS, compare, holm, main, per_seed_values


def _runs(values: dict[str, dict[str, list[float]]]) -> list[dict]:
    runs = []
    for algo, metrics in values.items():
        for seed in range(len(next(iter(metrics.values())))):
            runs.append(
                {"algo": algo, "seed": 100 + seed, "n_followers": None, **{m: v[seed] for m, v in metrics.items()}}
            )
    return runs


BASE = {"MCR": [50.0, 55.0, 60.0, 52.0, 58.0], "FKR": [5.0, 6.0, 4.0, 7.0, 5.5]}
STUDY = {
    "maddpg": BASE,
    "pemaddpg": {"MCR": [90.0, 92.0, 95.0, 91.0, 93.0], "FKR": [5.5, 5.0, 6.5, 4.5, 6.0]},
    "maddpg_per": {"MCR": [51.0, 57.0, 59.0, 53.0, 56.0], "FKR": BASE["FKR"]},
    "maddpg_noise": {"MCR": [60.0, 61.0, 66.0, 58.0, 63.0], "FKR": BASE["FKR"]},
    "maddpg_attention": {"MCR": [49.0, 56.0, 61.0, 50.0, 57.0], "FKR": BASE["FKR"]},
}


def test_holm_steps_down_and_keeps_the_order():
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5, 0.001]) == pytest.approx([0.5, 0.002])


def test_a_large_gap_is_found_and_equal_arms_are_not():
    results = {(r.algo, r.metric): r for r in compare(_runs(STUDY))}
    assert [(r.algo, r.metric) for r in compare(_runs(STUDY))] == list(COMPARISONS)
    big = results[("pemaddpg", "MCR")]
    assert big.difference == pytest.approx(37.2) and big.interval[0] > 30 and big.interval[1] < 45
    assert big.p_holm < 0.001 and big.p_holm >= big.p_value
    assert results[("pemaddpg", "FKR")].p_holm > 0.5 and results[("maddpg_per", "MCR")].p_holm > 0.5
    assert results[("maddpg_per", "MCR")].interval[0] < 0 < results[("maddpg_per", "MCR")].interval[1]


def test_every_seed_must_have_the_metric_and_every_arm_must_exist():
    runs = _runs(STUDY)
    runs[0]["MCR"] = None
    with pytest.raises(ValueError, match="has no MCR"):
        compare(runs)
    with pytest.raises(ValueError, match="no run of maddpg_noise"):
        compare(_runs({k: v for k, v in STUDY.items() if k != "maddpg_noise"}))
    # the scalability runs (n_followers set) are not the base setting's seeds
    extra = [*_runs(STUDY), {"algo": "maddpg", "seed": 0, "n_followers": 4, "MCR": 0.0}]
    assert per_seed_values(extra, "maddpg", "MCR") == tuple(BASE["MCR"])


def test_the_command_writes_the_table_beside_the_summary(tmp_path, capsys):
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps({"runs": _runs(STUDY)}))
    out = main([str(summary)])
    assert out == tmp_path / "protocol_tests.md" and "| pemaddpg | MCR |" in out.read_text()
    assert f"wrote {out}" in capsys.readouterr().out


def test_the_command_refuses_a_study_with_one_seed_per_arm(tmp_path, capsys):
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps({"runs": [run for run in _runs(STUDY) if run["seed"] == 100]}))
    with pytest.raises(SystemExit):
        main([str(summary)])
    assert "needs at least 2 seeds per arm, the summary has 1 and 1" in capsys.readouterr().err
    assert not (tmp_path / "protocol_tests.md").exists()
