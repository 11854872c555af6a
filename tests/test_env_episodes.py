"""Each reward term, each way an episode ends, determinism, and the reward ordering."""

import math

import numpy as np
import pytest

from urban_uav import City, RewardWeights, Scenario, ScriptedPlanner, urban_inspection_v0

STRAIGHT = np.array([0.0, 0.0, 0.0], np.float32)


def scenario(boxes=(), start=(1000.0, 1000.0, 100.0), heading=0.0, target=(1900.0, 1000.0, 100.0)) -> Scenario:
    """A hand-made scenario; ``boxes`` are (x0, y0, x1, y1, height)."""
    b = np.array(boxes, dtype=float).reshape(-1, 5)
    city = City(np.column_stack((b[:, :2], np.zeros(len(b)))), np.column_stack((b[:, 2:4], b[:, 4])))
    return Scenario(city=city, start=np.array(start), heading=heading, target=np.array(target))


def run(env, policy, seed=None, sc=None):
    """Play one episode; returns per-agent returns, summed terms of the leader/follower_0, last infos."""
    obs, _ = env.reset(seed=seed, options={"scenario": sc} if sc is not None else None)
    returns = dict.fromkeys(env.possible_agents, 0.0)
    steps = 0
    while env.agents:
        obs, rewards, _, _, infos = env.step(policy(obs))
        steps += 1
        for a, r in rewards.items():
            returns[a] += r
    return returns, infos, steps


def const(action):
    return lambda obs: {a: np.asarray(action, np.float32) for a in obs}


# ---------------------------------------------------------------------------------------- endings
def test_flying_into_a_building_collides():
    env = urban_inspection_v0.parallel_env()
    sc = scenario(boxes=[(1100.0, 950.0, 1200.0, 1050.0, 300.0)])  # 100 m ahead of the leader
    returns, infos, steps = run(env, const(STRAIGHT), sc=sc)
    m = infos["leader"]["episode_metrics"]
    assert m["end_cause"] == "collision" and m["OAR"] == 0.0 and m["MCR"] == 0.0 and m["BVR"] == 0.0
    assert m["end_detail"] == "building" and infos["leader"]["is_success"] is False
    # The followers fly beside and behind the leader, past the building's sides: only the leader hit it.
    assert infos["follower_0"]["end_agents"] == ("leader",) and m["end_agents"] == "leader"
    assert steps == math.ceil(100.0 / 5.0)  # 10 m/s * 0.5 s per step; the segment crossing the wall counts
    for a in env.possible_agents:
        assert infos[a]["reward_terms"]["failure"] == -100.0


def test_a_thin_wall_cannot_be_skipped():
    env = urban_inspection_v0.parallel_env(limits={"v_max": 18.0})
    # 1 m thick wall at a non-integer number of steps: no step end lands inside it.
    sc = scenario(boxes=[(1102.5, 900.0, 1103.5, 1100.0, 300.0)])
    _, infos, _ = run(env, const([1.0, 0.0, 0.0]), sc=sc)
    assert infos["leader"]["episode_metrics"]["end_cause"] == "collision"


def test_overflying_a_low_building_is_safe():
    env = urban_inspection_v0.parallel_env(max_steps=40)
    sc = scenario(boxes=[(1100.0, 950.0, 1200.0, 1050.0, 50.0)])
    _, infos, _ = run(env, const(STRAIGHT), sc=sc)
    assert infos["leader"]["episode_metrics"]["end_cause"] == "timeout"


def test_uav_collision_ends_the_episode():
    env = urban_inspection_v0.parallel_env(
        n_followers=1, formation_distance=20.0, collision_radius=25.0, start_wall_clearance=400.0
    )
    _, infos, steps = run(env, const(STRAIGHT), sc=scenario())
    m = infos["follower_0"]["episode_metrics"]
    assert steps == 1 and m["end_cause"] == "collision" and m["end_detail"] == "uav"
    assert infos["leader"]["end_agents"] == ("leader", "follower_0")


def test_leaving_the_airspace_is_a_boundary_failure_and_not_obstacle_avoidance():
    env = urban_inspection_v0.parallel_env()
    _, infos, steps = run(env, const([0.0, 0.0, 1.0]), sc=scenario())  # climb at theta_max
    m = infos["leader"]["episode_metrics"]
    assert m["end_cause"] == "out_of_bounds" and m["end_detail"] == "ceiling" == infos["leader"]["end_detail"]
    assert m["OAR"] == 0.0 and m["BVR"] == 1.0 and m["MCR"] == 0.0
    assert infos["leader"]["end_agents"] == tuple(env.possible_agents)  # all climbed out together
    assert steps == math.ceil(100.0 / (5.0 * math.sin(math.pi / 6)))
    assert infos["follower_1"]["reward_terms"]["failure"] == -100.0


def test_leader_at_the_target_succeeds():
    env = urban_inspection_v0.parallel_env()
    _, infos, steps = run(env, const(STRAIGHT), sc=scenario(target=(1150.0, 1000.0, 100.0)))
    m = infos["leader"]["episode_metrics"]
    assert m["end_cause"] == "success" and m["MCR"] == 1.0 and infos["follower_0"]["is_success"] is True
    assert infos["leader"]["end_agents"] == () and m["end_agents"] == ""
    assert steps == math.ceil(100.0 / 5.0)  # within 50 m after 100 m of flight
    assert m["FD"] == pytest.approx(5.0 * steps)
    for a in env.possible_agents:
        assert infos[a]["reward_terms"]["success"] == 100.0


def test_truncation_at_max_steps():
    env = urban_inspection_v0.parallel_env(max_steps=7)
    env.reset(seed=0)
    for t in range(7):
        _, _, terms, truncs, infos = env.step({a: np.array([-1.0, 0.0, 0.0], np.float32) for a in env.agents})
        assert not any(terms.values())
        assert all(truncs.values()) == (t == 6)
    assert infos["leader"]["episode_metrics"]["end_cause"] == "timeout"


# ------------------------------------------------------------------------------------- reward terms
def test_time_term():
    env = urban_inspection_v0.parallel_env(max_steps=2)
    _, infos, _ = run(env, const(STRAIGHT), sc=scenario())
    assert all(infos[a]["reward_terms"]["time"] == -0.01 for a in env.possible_agents)


def test_boundary_term():
    env = urban_inspection_v0.parallel_env()
    env.reset(options={"scenario": scenario(start=(1000.0, 1000.0, 50.0))})
    _, _, _, _, infos = env.step({a: STRAIGHT for a in env.agents})
    # 30 m above the floor (20 m) inside the 50 m margin: -(50 - 30) / 50.
    assert infos["leader"]["reward_terms"]["boundary"] == pytest.approx(-0.4)
    env.reset(options={"scenario": scenario()})
    _, _, _, _, infos = env.step({a: STRAIGHT for a in env.agents})
    assert infos["leader"]["reward_terms"]["boundary"] == 0.0


def test_obstacle_term():
    env = urban_inspection_v0.parallel_env()
    # A building 15 m to the leader's left after the first step (y from 1015).
    env.reset(options={"scenario": scenario(boxes=[(900.0, 1015.0, 1100.0, 1100.0, 300.0)])})
    _, _, _, _, infos = env.step({a: STRAIGHT for a in env.agents})
    assert infos["leader"]["reward_terms"]["obstacle"] == pytest.approx(-(30.0 - 15.0) / 30.0)
    assert infos["follower_0"]["reward_terms"]["obstacle"] == 0.0


def test_target_term_is_clipped_progress():
    env = urban_inspection_v0.parallel_env()
    env.reset(options={"scenario": scenario()})
    _, _, _, _, infos = env.step({a: STRAIGHT for a in env.agents})
    # Straight at the target at 10 m/s: 5 m of progress, normalized by v_max dt = 9 m.
    assert infos["leader"]["reward_terms"]["target"] == pytest.approx(5.0 / 9.0)
    assert infos["follower_0"]["reward_terms"]["target"] == 0.0
    env.reset(options={"scenario": scenario(heading=math.pi)})  # flying away
    _, _, _, _, infos = env.step({a: STRAIGHT for a in env.agents})
    assert infos["leader"]["reward_terms"]["target"] == pytest.approx(-5.0 / 9.0)


def test_formation_term():
    env = urban_inspection_v0.parallel_env(n_followers=1)
    env.reset(options={"scenario": scenario()})
    # The leader brakes hard, the follower keeps going: the distance shrinks.
    _, _, _, _, infos = env.step({"leader": np.array([-1.0, 0, 0], np.float32), "follower_0": STRAIGHT})
    d = np.linalg.norm(env.history.positions[-1][1] - env.history.positions[-1][0])
    assert infos["follower_0"]["reward_terms"]["formation"] == pytest.approx(-abs(d - 300.0) / 300.0)
    assert infos["follower_0"]["reward_terms"]["formation"] < 0.0
    assert infos["leader"]["reward_terms"]["formation"] == 0.0


def test_velocity_cooperation_term():
    env = urban_inspection_v0.parallel_env(n_followers=2)
    env.reset(options={"scenario": scenario()})
    actions = {
        "leader": STRAIGHT,
        "follower_0": np.array([1.0, 1.0, 0.0], np.float32),
        "follower_1": np.array([1.0, -1.0, 0.0], np.float32),
    }
    _, _, _, _, infos = env.step(actions)
    dv = 0.75  # followers 10.75 m/s, leader 10 m/s
    dpsi = 0.3  # +-0.6 rad/s * 0.5 s
    expected_follower = -0.5 * 0.5 * (dv / 18.0 + dpsi / math.pi)
    assert infos["follower_0"]["reward_terms"]["velocity"] == pytest.approx(expected_follower)
    assert infos["follower_1"]["reward_terms"]["velocity"] == pytest.approx(expected_follower)
    # Leader: against the mean speed (10.75) and the circular-mean heading (0, the two cancel).
    assert infos["leader"]["reward_terms"]["velocity"] == pytest.approx(-0.5 * 0.5 * dv / 18.0)


def test_reward_weights_scale_terms():
    env = urban_inspection_v0.parallel_env(reward_weights={"target": 2.0, "time": 0.0})
    env.reset(options={"scenario": scenario()})
    _, _, _, _, infos = env.step({a: STRAIGHT for a in env.agents})
    assert infos["leader"]["reward_terms"]["target"] == pytest.approx(10.0 / 9.0)
    assert infos["leader"]["reward_terms"]["time"] == 0.0


def test_per_step_bound_and_gamma_condition():
    w = RewardWeights()
    assert w.per_step_bound() == pytest.approx(3.51)
    assert w.per_step_bound() / (1 - 0.95) < w.failure_penalty
    assert 0.95 < w.max_gamma() < 0.97
    assert RewardWeights(failure_penalty=1000.0).max_gamma() > 0.99


def test_terms_stay_in_their_ranges_under_random_actions():
    env = urban_inspection_v0.parallel_env()
    env.reset(seed=5)
    rng = np.random.default_rng(5)
    bound = RewardWeights().per_step_bound()
    for _ in range(300):
        _, rewards, _, _, infos = env.step({a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents})
        for a, info in infos.items():
            t = info["reward_terms"]
            assert -1.0 <= t["boundary"] <= 0 and -1.0 <= t["obstacle"] <= 0 and -1.0 <= t["target"] <= 1.0
            assert -1.0 <= t["formation"] <= 0 and -0.5 <= t["velocity"] <= 0
            per_step = rewards[a] - t["success"] - t["failure"]
            assert -bound - 1e-9 <= per_step <= 1.0
        if not env.agents:
            env.reset()


# ----------------------------------------------------------------------------- ordering, determinism
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_crash_below_hover_below_planner_for_every_agent(seed):
    env = urban_inspection_v0.parallel_env()
    crash, crash_info, _ = run(env, const([1.0, 0.0, -1.0]), seed=seed)  # dive into the floor
    hover, hover_info, hover_steps = run(env, const([-1.0, 0.0, 0.0]), seed=seed)  # brake to zero speed
    planner = ScriptedPlanner(env)
    plan, plan_info, _ = run(env, planner.act, seed=seed)
    assert crash_info["leader"]["episode_metrics"]["end_cause"] == "out_of_bounds"
    assert hover_info["leader"]["episode_metrics"]["end_cause"] == "timeout" and hover_steps == 1000
    assert plan_info["leader"]["is_success"]
    for a in env.possible_agents:
        assert crash[a] < hover[a] < plan[a], (a, crash[a], hover[a], plan[a])


def test_same_seed_same_actions_same_trajectory():
    def trajectory():
        env = urban_inspection_v0.parallel_env()
        env.reset(seed=11)
        rng = np.random.default_rng(0)
        rewards = []
        while env.agents and len(rewards) < 150:
            _, r, _, _, _ = env.step({a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents})
            rewards.append(list(r.values()))
        return env.history.positions_array(), np.array(rewards), env.scenario.city.box_max

    p1, r1, b1 = trajectory()
    p2, r2, b2 = trajectory()
    assert np.array_equal(p1, p2) and np.array_equal(r1, r2) and np.array_equal(b1, b2)


def test_different_seeds_give_different_cities_and_fixed_layout_keeps_one():
    env = urban_inspection_v0.parallel_env()
    env.reset(seed=1)
    a = env.scenario.city.box_min.copy()
    env.reset(seed=2)
    assert not np.array_equal(a, env.scenario.city.box_min)
    env.reset()  # no seed: the stream moves on
    assert not np.array_equal(a, env.scenario.city.box_min)
    fixed = urban_inspection_v0.parallel_env(layout="fixed", layout_seed=4)
    fixed.reset(seed=1)
    first = fixed.scenario
    fixed.reset(seed=2)
    assert fixed.scenario is first
    other = urban_inspection_v0.parallel_env(layout="fixed", layout_seed=4)
    other.reset()
    assert np.array_equal(other.scenario.city.box_min, first.city.box_min)
