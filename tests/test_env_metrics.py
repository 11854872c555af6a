"""Episode metrics and their aggregation, on hand-made episodes."""

import math

import numpy as np
import pytest

from urban_uav import aggregate_metrics
from urban_uav.metrics import EpisodeMetricsTracker


def test_tracker_on_a_hand_made_episode():
    tr = EpisodeMetricsTracker(dt=0.5)
    # (in formation, leader speed, step length, control): step 4 is in formation but hovering.
    steps = [(True, 10.0, 5.0, 0.5), (False, 12.0, 6.0, 1.0), (True, 8.0, 4.0, 0.0), (True, 1.9, 5.0, 0.25)]
    for in_formation, speed, length, control in steps:
        tr.update(in_formation, speed, length, control)
    m = tr.result("success")
    expected = {"MCR": 1.0, "OAR": 1.0, "BVR": 0.0, "FKR": 0.5, "FT": 4.0, "FD": 20.0, "EP": 0.5 * 1.75}
    assert m == {**expected, "end_cause": "success", "end_detail": "", "end_agents": ""}
    collision = tr.result("collision", "uav", ("leader", "follower_1"))
    assert collision["OAR"] == 0.0 and collision["MCR"] == 0.0 and collision["BVR"] == 0.0
    assert collision["end_agents"] == "leader follower_1"
    assert tr.result("collision", end_agents=("leader",))["end_detail"] == "building"
    for side in ("floor", "ceiling", "wall"):  # an airspace exit is neither avoided nor a collision
        exit_ = tr.result("out_of_bounds", side, ("follower_0",))
        assert exit_["OAR"] == 0.0 and exit_["BVR"] == 1.0 and exit_["end_detail"] == side
    tr.reset()
    assert tr.result("timeout")["FT"] == 0.0 and tr.result("timeout")["FKR"] == 0.0
    with pytest.raises(ValueError, match="end_cause"):
        tr.result("crash")
    with pytest.raises(ValueError, match="end_detail"):
        tr.result("out_of_bounds", "building", ("leader",))
    # Who failed is part of a failure's record, and a success or a timeout has no one to name.
    with pytest.raises(ValueError, match="end_agents"):
        tr.result("collision", "building")
    with pytest.raises(ValueError, match="end_agents"):
        tr.result("timeout", end_agents=("leader",))


def test_fkr_needs_a_moving_leader():
    tr = EpisodeMetricsTracker(dt=0.5)
    for speed in (0.0, 1.99, 2.0, 18.0):
        tr.update(True, speed, 0.0, 0.0)
    assert tr.result("timeout")["FKR"] == 0.5  # the two steps below 2 m/s count as not kept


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
    assert agg["BVR"] == 0.0  # rows without a BVR entry count from their end cause
    assert agg["MCR_std"] == pytest.approx(50.0)
    assert agg["FT"] == 250.0 and agg["FT_std"] == 50.0
    assert agg["FD"] == 1200.0 and agg["EP"] == 15.0


def test_aggregate_without_success_gives_nan_efficiency():
    agg = aggregate_metrics([{"MCR": 0.0, "OAR": 0.0, "FKR": 0.0, "FT": 5.0, "FD": 1.0, "EP": 1.0}])
    assert agg["BVR"] == 0.0
    assert agg["n_success"] == 0 and math.isnan(agg["FT"]) and math.isnan(agg["EP_std"])
    with pytest.raises(ValueError):
        aggregate_metrics([])


def test_env_metrics_match_the_recorded_episode():
    from urban_uav import urban_inspection_v0

    env = urban_inspection_v0.parallel_env(max_steps=60)
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    actions_log, speeds = [], []
    while env.agents:
        acts = {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents}
        actions_log.append(np.stack(list(acts.values())))
        _, _, _, _, infos = env.step(acts)
        speeds.append(env._speed[0])
    m = infos["leader"]["episode_metrics"]
    p = env.history.positions_array()
    assert m["FT"] == len(actions_log) == p.shape[0] - 1
    assert m["FD"] == pytest.approx(np.linalg.norm(np.diff(p[:, 0], axis=0), axis=1).sum())
    assert m["EP"] == pytest.approx(0.5 * sum(float(np.mean(a.astype(float) ** 2)) for a in actions_log))
    d = env.history.follower_leader_distances()[1:]
    moving = np.array(speeds) >= 2.0
    assert m["FKR"] == pytest.approx(np.mean(np.all(np.abs(d - 300.0) <= 30.0, axis=1) & moving))


# ------------------------------------------------------------------ hand-made episodes in the env
def _episode(env, action, sc=None):
    obs, _ = env.reset(seed=0, options={"scenario": sc} if sc is not None else None)
    while env.agents:
        _, _, _, _, infos = env.step({a: np.asarray(action, np.float32) for a in env.agents})
    return infos["leader"]


def test_floor_dive_ceiling_exit_and_hover_metrics():
    from urban_uav import urban_inspection_v0

    env = urban_inspection_v0.parallel_env(n_buildings=0)
    dive = _episode(env, [1.0, 0.0, -1.0])  # full speed, full pitch down: the floor after ~20 steps
    climb = _episode(env, [1.0, 0.0, 1.0])
    episodes = [dive["episode_metrics"], climb["episode_metrics"]]
    assert dive["end_detail"] == "floor" and climb["end_detail"] == "ceiling"
    for m in episodes:
        assert m["end_cause"] == "out_of_bounds" and m["OAR"] == 0.0 and m["BVR"] == 1.0 and m["FT"] <= 25
    env = urban_inspection_v0.parallel_env(n_buildings=0, max_steps=60)
    hover = _episode(env, [-1.0, 0.0, 0.0])["episode_metrics"]  # stopped after 20 steps, formation intact
    assert hover["end_cause"] == "timeout" and hover["OAR"] == 1.0 and hover["BVR"] == 0.0
    # Only the first steps, while the leader still flies at >= 2 m/s, count as formation kept.
    assert 0.0 < hover["FKR"] <= 17 / 60
    episodes.append(hover)
    agg = aggregate_metrics(episodes)
    assert agg["OAR"] == pytest.approx(100 / 3) and agg["BVR"] == pytest.approx(200 / 3) and agg["MCR"] == 0.0
