"""Task v1: the altitude command keeps every UAV in the airspace, the reward orders crash < hover < planner."""

import itertools
import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from urban_uav import RewardWeights, ScriptedPlanner, urban_inspection_v0, urban_inspection_v1
from urban_uav.dynamics import AltitudeHold, SpeedHold, UAVLimits, integrate, wrap_angle
from urban_uav.rewards import TERM_NAMES, compute_rewards

#: The 27 corner and centre actions of [-1, 1]^3.
CORNERS = np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=3)))
FLOOR, CEILING = 20.0, 200.0


def test_v1_api_name_and_settings():
    parallel_api_test(urban_inspection_v1.parallel_env(), num_cycles=100)
    env = urban_inspection_v1.parallel_env(reward_weights={"velocity": 0.3})
    assert env.metadata["name"] == "urban_inspection_v1"
    assert urban_inspection_v0.parallel_env().metadata["name"] == "urban_inspection_v0"
    assert env.config.altitude_control == "altitude" and env.config.relative_scale == 100.0
    # A dict overrides single v1 weights; the rest stay v1's.
    assert env.weights.velocity == 0.3 and env.weights.team == urban_inspection_v1.REWARD_WEIGHTS.team
    assert urban_inspection_v1.REWARD_WEIGHTS.max_gamma() > 0.99
    assert RewardWeights().max_gamma() == pytest.approx(0.9649)  # v0's weights unchanged
    # The paper's quantities are kept.
    for mod in (urban_inspection_v0, urban_inspection_v1):
        cfg = mod.parallel_env().config
        assert cfg.altitude_range == (FLOOR, CEILING) and cfg.formation_distance == 300.0
        assert cfg.limits == UAVLimits() and cfg.limits.theta_max == pytest.approx(math.pi / 6)


def test_altitude_hold_never_overshoots_and_keeps_the_pitch_limit():
    # Dynamics only, vectorized: every corner action from 20 start altitudes across the whole airspace
    # and 3 start speeds, 1000 steps; the altitude moves monotonically towards the command.
    hold = AltitudeHold(30.0, 190.0, 0.5)
    limits = UAVLimits()
    z0 = np.linspace(21.0, 199.0, 20)
    grid = np.array([(*a, z, v) for a in CORNERS for z in z0 for v in (2.0, 10.0, 18.0)])
    n = len(grid)
    action, pos, speed = grid[:, :3], np.zeros((n, 3)), grid[:, 4].copy()
    pos[:, 2] = grid[:, 3]
    heading = np.zeros(n)
    accel, yaw = np.full(n, limits.leader_accel), np.full(n, limits.leader_yaw_rate)
    command = hold.command(action[:, 2])
    lo, hi = np.minimum(pos[:, 2], command), np.maximum(pos[:, 2], command)
    for _ in range(1000):
        err = np.abs(command - pos[:, 2])
        pos, speed, heading, pitch, _ = integrate(pos, speed, heading, action, accel, yaw, limits, 0.5, hold)
        assert np.all(np.abs(pitch) <= limits.theta_max + 1e-12)
        assert np.all(np.abs(command - pos[:, 2]) <= err + 1e-9)  # never farther from the command
        assert np.all((pos[:, 2] >= lo - 1e-9) & (pos[:, 2] <= hi + 1e-9))
    moving = speed > 0
    assert np.allclose(pos[moving, 2], command[moving], atol=1e-6)  # and it gets there
    assert hold.action(hold.command(np.array([-1.0, 0.0, 0.5]))) == pytest.approx([-1.0, 0.0, 0.5])


def test_speed_hold_never_overshoots_and_keeps_the_acceleration_bound():
    # Dynamics only: every corner action from 10 start speeds in [0, v_max], 200 steps; the speed moves
    # monotonically towards the commanded one, by at most the acceleration bound per step.
    hold = SpeedHold(0.0, 18.0, 0.5)
    limits = UAVLimits()
    grid = np.array([(*a, v) for a in CORNERS for v in np.linspace(0.0, 18.0, 10)])
    n = len(grid)
    action, pos, speed, heading = grid[:, :3], np.zeros((n, 3)), grid[:, 3].copy(), np.zeros(n)
    pos[:, 2] = 100.0
    accel, yaw = np.full(n, limits.leader_accel), np.full(n, limits.leader_yaw_rate)
    command = hold.command(action[:, 0])
    for _ in range(200):
        err, before = np.abs(command - speed), speed
        pos, speed, heading, _, _ = integrate(pos, speed, heading, action, accel, yaw, limits, 0.5, None, hold)
        assert np.all(np.abs(speed - before) <= limits.leader_accel * 0.5 + 1e-12)
        assert np.all(np.abs(command - speed) <= err + 1e-12)  # never farther from the command, no overshoot
    assert np.allclose(speed, command, atol=1e-6)  # and it gets there
    assert hold.action(hold.command(np.array([-1.0, 0.0, 0.5]))) == pytest.approx([-1.0, 0.0, 0.5])


def test_a_small_negative_speed_action_cruises_where_the_same_acceleration_action_stops():
    # The hover collapse of a deterministic actor: its accel output a little below 0 brakes the leader to a
    # standstill; as a speed command the same output is a cruise speed.
    action = np.tile([-0.2, 0.0, 0.0], (3, 1))
    speeds = {}
    for control in ("acceleration", "speed"):
        env = urban_inspection_v1.parallel_env(speed_control=control, n_buildings=0, max_steps=100)
        env.reset_arrays(0)
        for _ in range(100):
            env.step_arrays(action)
        speeds[control] = env._speed[0]
    assert speeds["acceleration"] == pytest.approx(0.0, abs=1e-9)
    assert speeds["speed"] == pytest.approx(0.8 * 9.0)  # -0.2 commands 7.2 m/s of [0, 18]
    env = urban_inspection_v1.parallel_env(speed_control="speed", speed_command=(4.0, 16.0))
    assert env.config.speed_hold == SpeedHold(4.0, 16.0, 0.5)
    assert urban_inspection_v1.parallel_env().config.speed_hold is None  # v1's default: the acceleration action
    for bad, match in (
        ({"speed_control": "throttle"}, "speed_control must be"),
        ({"speed_command": (0.0, 20.0)}, r"inside \[0, limits.v_max=18.0\]"),
        ({"speed_gain": 3.0}, "speed_gain must be positive with speed_gain \\* dt <= 1"),
    ):
        with pytest.raises(ValueError, match=match):
            urban_inspection_v1.parallel_env(**bad)


def _fly(env, policy, seed):
    """One episode with ``policy(obs_array, t) -> actions (N, 3)``; returns the last info and the z range."""
    obs = env.reset_arrays(seed)
    z_lo = z_hi = env._pos[:, 2].copy()
    t = 0
    while env.agents:
        obs, _, _, _, info = env.step_arrays(policy(obs, t))
        z_lo, z_hi = np.minimum(z_lo, env._pos[:, 2]), np.maximum(z_hi, env._pos[:, 2])
        t += 1
    return info, z_lo.min(), z_hi.max()


@pytest.mark.parametrize("a", CORNERS, ids=lambda a: "_".join(f"{v:+.0f}" for v in a))
def test_every_constant_corner_action_stays_inside_floor_and_ceiling(a):
    # Each of the 27 actions on 20 seeds. 60 steps do not weaken the claim: by then every UAV has reached
    # its commanded altitude or stopped (asserted), and from there the hold law keeps it (the test above).
    env = urban_inspection_v1.parallel_env(max_steps=60)
    hold = env.config.altitude_hold
    n = env.config.n_agents
    for seed in range(20):
        info, z_lo, z_hi = _fly(env, lambda obs, t, a=a: np.tile(a, (n, 1)), seed)
        m = info["episode_metrics"]
        # Straight flight can reach a side wall or a building; never the floor or the ceiling.
        assert info["end_detail"] not in ("floor", "ceiling"), (a, seed, m)
        assert FLOOR < z_lo and z_hi < CEILING, (a, seed, z_lo, z_hi)
        if m["end_cause"] == "timeout":
            settled = (np.abs(env._pos[:, 2] - hold.command(a[2])) < 1.0) | (env._speed == 0.0)
            assert settled.all(), (a, seed, env._pos[:, 2], env._speed)


@pytest.mark.slow
def test_untrained_actor_with_noise_stays_inside_floor_and_ceiling():
    # A random tanh MLP per seed (weights N(0, 1/fan_in), output bias N(0, 0.5): an untrained actor is
    # nearly state-independent and biased), plus N(0, 0.2) noise, clipped: whole episodes.
    env = urban_inspection_v1.parallel_env()
    dim, n = env.obs_layout.obs_dim, env.config.n_agents
    exits = []
    for seed in range(20):
        rng = np.random.default_rng(100 + seed)
        w1 = rng.normal(0.0, 1.0 / math.sqrt(dim), (n, dim, 32))
        w2 = rng.normal(0.0, 1.0 / math.sqrt(32), (n, 32, 3))
        b2 = rng.normal(0.0, 0.5, (n, 3))

        def actor(obs, t, rng=rng, w1=w1, w2=w2, b2=b2):
            mean = np.tanh(np.einsum("nh,nhk->nk", np.tanh(np.einsum("nd,ndh->nh", obs, w1)), w2) + b2)
            return np.clip(mean + rng.normal(0.0, 0.2, mean.shape), -1.0, 1.0)

        info, z_lo, z_hi = _fly(env, actor, seed)
        exits.append(info["end_detail"])
        assert FLOOR < z_lo and z_hi < CEILING, (seed, z_lo, z_hi)
    assert not {"floor", "ceiling"} & set(exits), exits


# ------------------------------------------------------------------ the reward orders the behaviours
GAMMAS = (0.95, 0.99)


def _returns(env, policy, seeds, extrapolate_when_still=False):
    """Mean discounted return from the start per gamma and agent over ``seeds``.

    With ``extrapolate_when_still``, once every UAV has stopped (the state, so the reward, no longer
    changes) the rest of the episode up to the timeout is summed in closed form instead of stepped.
    """
    out = {g: dict.fromkeys(env.possible_agents, 0.0) for g in GAMMAS}
    for seed in seeds:
        obs = env.reset_arrays(seed)
        t = 0
        while env.agents:
            obs, rewards, _, _, _ = env.step_arrays(policy(env, obs, t))
            for g in GAMMAS:
                for i, a in enumerate(env.possible_agents):
                    out[g][a] += g**t * rewards[i] / len(seeds)
            t += 1
            if extrapolate_when_still and env.agents and np.all(env._speed == 0.0):
                _, again, _, _, _ = env.step_arrays(policy(env, obs, t))
                assert np.array_equal(again, rewards)  # still: the same reward every step
                rest = env.config.max_steps - t  # steps t .. max_steps - 1, this one included
                for g in GAMMAS:
                    for i, a in enumerate(env.possible_agents):
                        out[g][a] += g**t * (1.0 - g**rest) / (1.0 - g) * rewards[i] / len(seeds)
                break
    return out


def _hover(env, obs, t):
    return np.tile([-1.0, 0.0, 0.0], (env.config.n_agents, 1))  # brake, hold the middle altitude


def _crash(env, obs, t):
    # Full speed at the lowest commanded altitude (below every roof) into the building nearest the leader.
    centers = 0.5 * (env.scenario.city.box_min + env.scenario.city.box_max)
    goal = centers[np.argmin(np.linalg.norm(centers[:, :2] - env._pos[0, :2], axis=1))]
    want = np.arctan2(goal[1] - env._pos[:, 1], goal[0] - env._pos[:, 0])
    yaw = np.clip(3.0 * wrap_angle(want - env._heading), -1.0, 1.0)
    return np.stack((np.ones_like(yaw), yaw, -np.ones_like(yaw)), axis=1)


@pytest.mark.slow
def test_crash_is_worse_than_hovering_which_is_worse_than_the_planner():
    env = urban_inspection_v1.parallel_env()
    planner = ScriptedPlanner(env)
    seeds = range(20)
    crash = _returns(env, _crash, seeds)
    hover = _returns(env, _hover, seeds, extrapolate_when_still=True)
    plan = _returns(env, lambda env, obs, t: planner.act_array(obs), seeds)
    for g in GAMMAS:
        for a in env.possible_agents:
            assert crash[g][a] < hover[g][a] < plan[g][a], (g, a, crash[g][a], hover[g][a], plan[g][a])


def test_potential_shaping_telescopes():
    # sum_t gamma^t F_t = -phi(s_0) (+ gamma^T phi(s_T) at a timeout): the shaping adds a constant per start.
    gamma = 0.97
    for seed, max_steps, end in ((0, 40, "timeout"), (3, 1000, "success")):  # 900 m+ need > 45 steps
        env = urban_inspection_v1.parallel_env(progress_shaping="potential", shaping_gamma=gamma, max_steps=max_steps)
        planner = ScriptedPlanner(env)
        scale = env.weights.target / (env.limits.v_max * env.config.dt)
        obs, _ = env.reset(seed=seed)
        d0 = math.dist(env._pos[0], env.scenario.target)
        total, t = 0.0, 0
        while env.agents:
            obs, _, _, _, infos = env.step(planner.act(obs))
            total += gamma**t * infos["leader"]["reward_terms"]["target"]
            t += 1
        assert infos["leader"]["episode_metrics"]["end_cause"] == end
        tail = 0.0 if end == "success" else gamma**t * math.dist(env._pos[0], env.scenario.target)
        assert total == pytest.approx(scale * (d0 - tail), rel=1e-9)


def test_relative_vectors_resolve_the_formation_tolerance_and_the_target_sphere():
    env = urban_inspection_v1.parallel_env()
    lay, L = env.obs_layout, env.config.relative_scale
    obs = np.zeros((1, lay.obs_dim))
    obs[0, 11] = 0.1 * env.config.formation_distance  # a follower 30 m off its slot
    obs[0, 7] = env.config.target_radius  # the target sphere's edge
    obs[0, 10] = env.config.target_radius
    lay.squash_relative(obs, L)
    assert obs[0, 11] > 0.2 and obs[0, 7] > 0.3 and obs[0, 10] > 0.3  # v0: 0.015 and 0.025
    back = obs.copy()
    lay.expand_relative(back, L)
    assert back[0, [7, 10, 11]] == pytest.approx([50.0, 50.0, 30.0])
    # The env's observations match: a follower in its slot sees (0, 0, 0); the leader's distance.
    o, _ = env.reset(seed=3)
    d = math.dist(env.scenario.start, env.scenario.target)
    assert o["leader"][lay.ref][3] == pytest.approx(d / (d + L), rel=1e-6)
    assert np.allclose(o["follower_0"][lay.ref][4:8], 0.0, atol=1e-6)


def test_observations_stay_in_the_box_under_random_actions():
    env = urban_inspection_v1.parallel_env(n_followers=3)
    space = env.observation_space("leader")
    rng = np.random.default_rng(0)
    for seed in range(4):
        env.reset(seed=seed)
        for _ in range(150):
            obs, rewards, _, _, _ = env.step({a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents})
            assert all(space.contains(o) for o in obs.values()) and all(map(np.isfinite, rewards.values()))
            if not env.agents:
                break


def test_v1_refuses_non_finite_actions_and_too_many_followers():
    env = urban_inspection_v1.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="follower_0"):
        env.step({"leader": np.zeros(3), "follower_0": np.array([np.nan, 0, 0]), "follower_1": np.zeros(3)})
    with pytest.raises(ValueError, match="n_followers must lie in 1..8"):
        urban_inspection_v1.parallel_env(n_followers=12)


def test_team_term_charges_every_agent_while_the_leader_makes_no_progress():
    env = urban_inspection_v1.parallel_env(start_speed=0.0, n_buildings=0)
    team = urban_inspection_v1.REWARD_WEIGHTS.team
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.array([-1.0, 0.0, -0.25], np.float32) for a in env.agents})  # parked
    assert all(infos[a]["reward_terms"]["team"] == pytest.approx(-team / 2) for a in env.possible_agents)
    assert urban_inspection_v0.parallel_env().weights.team == 0.0  # v0: the term is always 0


def _formation_terms(formation_cost: str, distances: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
    n = distances.size + 1
    _, terms = compute_rewards(
        urban_inspection_v1.REWARD_WEIGHTS,
        wall_distance=np.full(n, 500.0),
        obstacle_distance=np.full(n, 500.0),
        target_distance=(1000.0, 1000.0),
        leader_distances=distances,
        speed=np.full(n, 10.0),
        heading=np.zeros(n),
        boundary_margin=50.0,
        safe_distance=30.0,
        formation_distance=300.0,
        v_max=20.0,
        dt=0.5,
        success=False,
        failure=False,
        formation_cost=formation_cost,
        previous_leader_distances=previous,
        formation_tolerance=0.1,
    )
    return terms[TERM_NAMES.index("formation"), 1:]


def test_the_closing_formation_cost_pays_for_closing_in_and_nothing_within_the_tolerance():
    w = urban_inspection_v1.REWARD_WEIGHTS.formation  # v_max dt = 10 m: the top closing rate per step
    previous = np.array([320.0, 700.0, 700.0, 700.0, 700.0, 900.0, 500.0, 290.0, 295.0])
    distances = np.array([325.0, 700.0, 690.0, 695.0, 710.0, 850.0, 330.0, 275.0, 265.0])
    # within the tolerance; holds a 400 m error; closes at the top rate; at half of it; falls away at the
    # top rate; closes faster than the top rate (clipped); reaches the tolerance's edge (10 % off); drifts
    # within the tolerance; drifts out of it
    expected = -0.5 * w * (1.0 - np.array([1.0, 0.0, 1.0, 0.5, -1.0, 1.0, 1.0, 1.0, -1.0]))
    np.testing.assert_allclose(_formation_terms("closing", distances, previous), expected)
    outside = _formation_terms("closing", np.array([340.0]), np.array([340.0]))  # just outside, holding
    assert outside == pytest.approx([-w / 2])  # the step at the edge: w / 2 (the capped cost's is 0.1 w)
    with pytest.raises(ValueError, match="previous_leader_distances"):
        _formation_terms("closing", distances)


def test_the_saturating_formation_cost_keeps_a_slope_where_the_capped_one_is_flat():
    w = urban_inspection_v1.REWARD_WEIGHTS.formation
    distances = np.array([300.0, 330.0, 600.0, 900.0, 1500.0, 3000.0])  # x = 0, 0.1, 1, 2, 4, 9
    x = np.abs(distances - 300.0) / 300.0
    capped, saturating = _formation_terms("capped", distances), _formation_terms("saturating", distances)
    np.testing.assert_allclose(capped, -w * np.minimum(x, 1.0))
    np.testing.assert_allclose(saturating, -w * x / (1.0 + x))
    assert np.all(np.diff(capped[2:]) == 0)  # flat from 2 d_form on: no gain from closing in
    assert np.all(np.diff(saturating) < 0) and saturating.min() > -w  # closing in always pays, same bound
    with pytest.raises(ValueError, match="formation_cost"):
        _formation_terms("linear", distances)


def test_formation_cost_is_an_env_setting_and_v1_keeps_the_capped_one():
    assert urban_inspection_v1.parallel_env().config.formation_cost == "capped"
    env = urban_inspection_v1.parallel_env(formation_cost="saturating", n_buildings=0)
    env.reset(seed=0)
    for _ in range(60):  # the leader speeds up, the followers brake: they fall behind past 2 d_form
        actions = {a: np.array([1.0 if a == "leader" else -1.0, 0.0, 0.0], np.float32) for a in env.agents}
        _, _, _, _, infos = env.step(actions)
    x = np.abs(np.linalg.norm(env._pos[1:] - env._pos[0], axis=1) - 300.0) / 300.0
    assert np.all(x > 1.0)
    w = urban_inspection_v1.REWARD_WEIGHTS.formation
    np.testing.assert_allclose(
        [infos[f]["reward_terms"]["formation"] for f in env.possible_agents[1:]], -w * x / (1 + x)
    )
    with pytest.raises(ValueError, match="formation_cost must be one of"):
        urban_inspection_v1.parallel_env(formation_cost="soft")


def test_the_env_pays_the_closing_cost_on_each_followers_distance_before_and_after_the_step():
    env = urban_inspection_v1.parallel_env(formation_cost="closing", n_buildings=0, speed_control="speed")
    env.reset(seed=0)
    w, v_dt = urban_inspection_v1.REWARD_WEIGHTS.formation, env.limits.v_max * env.config.dt
    paid = []
    for step in range(40):  # in the slot, then the leader cruises off while the followers brake
        before = np.linalg.norm(env._pos[1:] - env._pos[0], axis=1)
        speed = {"leader": 1.0 if step >= 5 else 0.0, "follower_0": -1.0, "follower_1": 0.0}
        _, _, _, _, infos = env.step({a: np.array([speed[a], 0.0, 0.0], np.float32) for a in env.agents})
        after = np.linalg.norm(env._pos[1:] - env._pos[0], axis=1)
        x, x_before = np.abs(after - 300.0) / 300.0, np.abs(before - 300.0) / 300.0
        p = np.where(x <= 0.1, 1.0, np.clip((x_before - x) * 300.0 / v_dt, -1.0, 1.0))
        got = [infos[f]["reward_terms"]["formation"] for f in env.possible_agents[1:]]
        np.testing.assert_allclose(got, -0.5 * w * (1.0 - p), atol=1e-9)
        paid.append(got)
    paid = np.array(paid)
    assert np.all(paid[:5] == 0.0) and paid[-1, 0] < paid[-1, 1] <= 0.0  # the braking follower pays most
