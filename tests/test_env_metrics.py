"""Episode metrics and their aggregation, on hand-made episodes."""

import math

import numpy as np
import pytest

from urban_uav import aggregate_metrics
from urban_uav.metrics import EpisodeMetricsTracker


def test_tracker_on_a_hand_made_episode():
    tr = EpisodeMetricsTracker(dt=0.5)
    steps = [(True, 5.0, 0.5), (False, 6.0, 1.0), (True, 4.0, 0.0), (True, 5.0, 0.25)]
    for in_formation, length, control in steps:
        tr.update(in_formation, length, control)
    m = tr.result("success")
    expected = {"MCR": 1.0, "OAR": 1.0, "FKR": 0.75, "FT": 4.0, "FD": 20.0, "EP": 0.5 * 1.75}
    assert m == {**expected, "end_cause": "success"}
    assert tr.result("collision")["OAR"] == 0.0 and tr.result("collision")["MCR"] == 0.0
    assert tr.result("out_of_bounds")["OAR"] == 1.0
    tr.reset()
    assert tr.result("timeout")["FT"] == 0.0 and tr.result("timeout")["FKR"] == 0.0
    with pytest.raises(ValueError, match="end_cause"):
        tr.result("crash")


def test_aggregate_counts_efficiency_over_successes_only():
    eps = [
        {"MCR": 1.0, "OAR": 1.0, "FKR": 0.5, "FT": 200.0, "FD": 1000.0, "EP": 10.0, "end_cause": "success"},
        {"MCR": 1.0, "OAR": 1.0, "FKR": 0.3, "FT": 300.0, "FD": 1400.0, "EP": 20.0, "end_cause": "success"},
        # An early crash: short and cheap, must not improve FT/FD/EP.
        {"MCR": 0.0, "OAR": 0.0, "FKR": 1.0, "FT": 3.0, "FD": 15.0, "EP": 0.1, "end_cause": "collision"},
        {"MCR": 0.0, "OAR": 1.0, "FKR": 0.2, "FT": 1000.0, "FD": 9000.0, "EP": 50.0, "end_cause": "timeout"},
    ]
    agg = aggregate_metrics(eps)
    assert agg["n_episodes"] == 4 and agg["n_success"] == 2
    assert agg["MCR"] == 50.0 and agg["OAR"] == 75.0 and agg["FKR"] == pytest.approx(50.0)
    assert agg["MCR_std"] == pytest.approx(50.0)
    assert agg["FT"] == 250.0 and agg["FT_std"] == 50.0
    assert agg["FD"] == 1200.0 and agg["EP"] == 15.0


def test_aggregate_without_success_gives_nan_efficiency():
    agg = aggregate_metrics([{"MCR": 0.0, "OAR": 0.0, "FKR": 0.0, "FT": 5.0, "FD": 1.0, "EP": 1.0}])
    assert agg["n_success"] == 0 and math.isnan(agg["FT"]) and math.isnan(agg["EP_std"])
    with pytest.raises(ValueError):
        aggregate_metrics([])


def test_env_metrics_match_the_recorded_episode():
    from urban_uav import urban_inspection_v0

    env = urban_inspection_v0.parallel_env(max_steps=60)
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    actions_log = []
    while env.agents:
        acts = {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents}
        actions_log.append(np.stack(list(acts.values())))
        _, _, _, _, infos = env.step(acts)
    m = infos["leader"]["episode_metrics"]
    p = env.history.positions_array()
    assert m["FT"] == len(actions_log) == p.shape[0] - 1
    assert m["FD"] == pytest.approx(np.linalg.norm(np.diff(p[:, 0], axis=0), axis=1).sum())
    assert m["EP"] == pytest.approx(0.5 * sum(float(np.mean(a.astype(float) ** 2)) for a in actions_log))
    d = env.history.follower_leader_distances()[1:]
    assert m["FKR"] == pytest.approx(np.mean(np.all(np.abs(d - 300.0) <= 30.0, axis=1)))
