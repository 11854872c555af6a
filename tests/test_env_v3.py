"""Task v3: v2 with the followers' reward reshaped (formation shaping, velocity term in tolerance, shared weight)."""

from dataclasses import asdict

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test

from urban_uav import ScriptedPlanner, urban_inspection_v2, urban_inspection_v3
from urban_uav.rewards import TERM_NAMES, compute_rewards, follower_max_gamma, formation_potential

#: v3 with its three follower-reward switches off: v2.
OFF = {"formation_shaping": False, "velocity_term_in_tolerance_only": False, "follower_shared_weight": 1.0}
TERM = {name: i for i, name in enumerate(TERM_NAMES)}
GAMMA = 0.99


def _rollout(env, seed: int, steps: int = 200, bias: float = 0.0) -> dict:
    """One seeded episode under seeded random actions: per step observations, rewards, weighted terms, infos.

    :param bias: a per-agent constant added to the actions (a wide spread drives followers far out or into walls).
    """
    rng = np.random.default_rng(seed)
    offsets = rng.uniform(-bias, bias, (len(env.possible_agents), 3))
    obs, _ = env.reset(seed=seed)
    out: dict = {"obs": [obs], "rewards": [], "terms": [], "infos": [], "terminated": False}
    for _ in range(steps):
        if not env.agents:
            break
        actions = {
            a: np.clip(rng.uniform(-1, 1, 3) + offsets[i], -1, 1).astype(np.float32) for i, a in enumerate(env.agents)
        }
        obs, rewards, terminations, _, infos = env.step(actions)
        out["obs"].append(obs)
        out["rewards"].append(np.array([rewards[a] for a in env.possible_agents]))
        out["terms"].append(np.array([[infos[a]["reward_terms"][t] for t in TERM_NAMES] for a in env.possible_agents]))
        out["infos"].append(infos)
        out["terminated"] = any(terminations.values())
    out["rewards"] = np.array(out["rewards"])  # (T, N)
    out["terms"] = np.array(out["terms"])  # (T, N, terms)
    out["distances"] = env.history.follower_leader_distances()  # (T + 1, N - 1)
    return out


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return np.array_equal(a, b)


def _deviation(distances: np.ndarray) -> np.ndarray:
    return np.abs(distances - 300.0) / 300.0


def test_v3_api_name_and_settings():
    parallel_api_test(urban_inspection_v3.parallel_env(), num_cycles=100)
    env = urban_inspection_v3.parallel_env(reward_weights={"velocity": 0.3}, follower_shared_weight=0.1)
    assert env.metadata["name"] == "urban_inspection_v3"
    cfg = env.config
    assert cfg.formation_shaping and cfg.velocity_term_in_tolerance_only and cfg.formation_shaping_weight == 0.9
    assert cfg.follower_shared_weight == 0.1 and urban_inspection_v3.parallel_env().config.follower_shared_weight == 1
    assert cfg.speed_control == "speed" and cfg.formation_cost == "closing" and cfg.relative_scale == 100.0  # v2's
    assert env.weights.velocity == 0.3 and env.weights.team == urban_inspection_v2.REWARD_WEIGHTS.team
    assert urban_inspection_v3.REWARD_WEIGHTS is urban_inspection_v2.REWARD_WEIGHTS
    # v2 is unchanged by v3's existence: all three switches are off there.
    v2 = urban_inspection_v2.parallel_env().config
    assert not v2.formation_shaping and not v2.velocity_term_in_tolerance_only and v2.follower_shared_weight == 1.0


@pytest.mark.parametrize("seed", [0, 3])
def test_v3_with_its_switches_off_is_v2_bit_for_bit(seed):
    v2 = _rollout(urban_inspection_v2.parallel_env(), seed)
    v3_off = _rollout(urban_inspection_v3.parallel_env(**OFF), seed)
    assert _same(v2["obs"], v3_off["obs"]) and _same(v2["infos"], v3_off["infos"])  # infos hold the reward terms
    assert np.array_equal(v2["rewards"], v3_off["rewards"]) and v2["terminated"] == v3_off["terminated"]
    v3 = _rollout(urban_inspection_v3.parallel_env(), seed)
    assert _same(v2["obs"], v3["obs"]) and not np.array_equal(v2["rewards"], v3["rewards"])  # the rewards differ


@pytest.mark.parametrize(
    "switch, changed",
    [
        ({"formation_shaping": True}, {"formation"}),
        ({"velocity_term_in_tolerance_only": True}, {"velocity"}),
        ({"follower_shared_weight": 0.1}, {"time", "team", "success"}),
    ],
)
@pytest.mark.parametrize("seed", [1, 4])
def test_each_switch_changes_only_its_followers_terms_and_never_the_leaders(switch, changed, seed):
    base = _rollout(urban_inspection_v3.parallel_env(**OFF), seed, steps=300, bias=0.5)
    alt = _rollout(urban_inspection_v3.parallel_env(**{**OFF, **switch}), seed, steps=300, bias=0.5)
    assert _same(base["obs"], alt["obs"])  # rewards never touch the flight
    assert np.array_equal(base["rewards"][:, 0], alt["rewards"][:, 0])  # the leader's reward
    assert np.array_equal(base["terms"][:, 0], alt["terms"][:, 0])  # and every term of it
    for name, i in TERM.items():
        same = np.array_equal(base["terms"][:, 1:, i], alt["terms"][:, 1:, i])
        assert same == (name not in changed or not base["terms"][:, 1:, i].any()), name
    assert not np.array_equal(base["rewards"][:, 1:], alt["rewards"][:, 1:])
    assert np.allclose(alt["terms"].sum(axis=2), alt["rewards"], rtol=0, atol=1e-12)  # the terms still sum up
    dev = _deviation(base["distances"][1:])  # after each step, (T, followers)
    if "velocity" in changed:
        inside = dev <= 0.1
        assert inside.any() and (~inside).any()  # both cases occur in the episode
        v_base, v_alt = base["terms"][:, 1:, TERM["velocity"]], alt["terms"][:, 1:, TERM["velocity"]]
        assert np.array_equal(v_alt[inside], v_base[inside]) and not v_alt[~inside].any()
    if "time" in changed:
        for name in changed:
            assert np.allclose(alt["terms"][:, 1:, TERM[name]], 0.1 * base["terms"][:, 1:, TERM[name]], rtol=1e-15)


def test_the_shared_weight_scales_success_but_never_the_failure_penalty():
    common = dict(
        wall_distance=np.full(3, 500.0),
        obstacle_distance=np.full(3, 500.0),
        target_distance=(100.0, 95.0),
        leader_distances=np.array([300.0, 500.0]),
        speed=np.array([10.0, 12.0, 3.0]),
        heading=np.array([0.0, 0.1, -0.2]),
        boundary_margin=50.0,
        safe_distance=30.0,
        formation_distance=300.0,
        v_max=18.0,
        dt=0.5,
        formation_cost="closing",
        previous_leader_distances=np.array([300.0, 505.0]),
    )
    w = urban_inspection_v3.REWARD_WEIGHTS
    for success, failure in ((True, False), (False, True)):
        _, base = compute_rewards(w, success=success, failure=failure, **common)
        _, alt = compute_rewards(w, success=success, failure=failure, follower_shared_weight=0.1, **common)
        assert np.array_equal(alt[:, 0], base[:, 0])
        assert np.array_equal(alt[[TERM["failure"]]], base[[TERM["failure"]]])
        assert np.allclose(alt[[0, 6, 7], 1:], 0.1 * base[[0, 6, 7], 1:], rtol=1e-15)
    assert base[TERM["failure"], 1:].tolist() == [-100.0, -100.0]


def test_the_shaping_has_a_slope_in_distance_and_is_zero_at_a_terminal_state():
    common = dict(
        wall_distance=np.full(2, 500.0),
        obstacle_distance=np.full(2, 500.0),
        target_distance=(500.0, 495.0),
        speed=np.array([10.0, 10.0]),
        heading=np.zeros(2),
        boundary_margin=50.0,
        safe_distance=30.0,
        formation_distance=300.0,
        v_max=18.0,
        dt=0.5,
        formation_cost="closing",
        formation_shaping_weight=0.9,
        formation_shaping_gamma=GAMMA,
    )
    w = urban_inspection_v3.REWARD_WEIGHTS

    def shaping(prev: float, now: float, terminal: bool = False) -> float:
        kw = dict(common, leader_distances=np.array([now]), previous_leader_distances=np.array([prev]))
        _, with_ = compute_rewards(w, success=False, failure=terminal, **kw)
        _, without = compute_rewards(w, success=False, failure=terminal, **{**kw, "formation_shaping_weight": None})
        return float(with_[TERM["formation"], 1] - without[TERM["formation"], 1])

    # Closing 100 m beyond the tolerance is worth 0.9 * 100 / 300 = 0.3 (4 steps of v2's 0.075), at 40 m or 900 m.
    for far in (40.0, 900.0):
        step = shaping(330.0 + far + 100.0, 330.0 + far)
        assert step == pytest.approx(0.3 + (1 - GAMMA) * 0.9 * far / 300.0, abs=1e-12)
        assert step / 0.075 == pytest.approx(4.0, abs=0.4)
    assert shaping(330.0, 320.0) == 0.0  # within the tolerance, phi = 0 on both sides
    assert shaping(900.0, 900.0) == pytest.approx((1 - GAMMA) * 0.9 * 570.0 / 300.0)  # holding: -(1 - gamma) phi
    assert shaping(900.0, 1000.0, terminal=True) == pytest.approx(0.9 * 570.0 / 300.0)  # phi(terminal) = 0
    assert shaping(100.0, 110.0) == pytest.approx(0.99 * -0.9 * 160 / 300 + 0.9 * 170 / 300)  # too close counts too
    dev = np.array([0.0, 0.1, 0.2, 2.0])
    assert formation_potential(dev, 0.1, 0.9).tolist() == pytest.approx([0.0, 0.0, -0.09, -1.71])


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    max_steps=st.integers(5, 250),
    bias=st.sampled_from([0.0, 0.6, 1.5]),
    shared=st.sampled_from([1.0, 0.1]),
)
def test_the_shaping_telescopes_to_discounted_potentials(seed, max_steps, bias, shared):
    """sum_t gamma^t F_t = gamma^T phi(s_T) - phi(s_0), phi(s_T) = 0 when the episode terminated, per follower."""
    kw = dict(max_steps=max_steps, velocity_term_in_tolerance_only=False, follower_shared_weight=shared)
    shaped = _rollout(urban_inspection_v3.parallel_env(**kw, formation_shaping=True), seed, max_steps, bias)
    plain = _rollout(urban_inspection_v3.parallel_env(**kw, formation_shaping=False), seed, max_steps, bias)
    assert _same(shaped["obs"], plain["obs"])
    f = shaped["terms"][:, 1:, TERM["formation"]] - plain["terms"][:, 1:, TERM["formation"]]  # (T, followers)
    t_end = f.shape[0]
    phi = formation_potential(_deviation(shaped["distances"]), 0.1, 0.9)  # (T + 1, followers)
    phi_end = np.zeros_like(phi[-1]) if shaped["terminated"] else phi[-1]
    discounted = (GAMMA ** np.arange(t_end))[:, None] * f
    assert np.allclose(discounted.sum(axis=0), GAMMA**t_end * phi_end - phi[0], rtol=0, atol=1e-9)
    assert np.array_equal(phi[0], np.zeros_like(phi[0]))  # every episode starts in formation
    # Step by step: F_t = gamma phi(s_t+1) - phi(s_t).
    phi_next = phi[1:].copy()
    if shaped["terminated"]:
        phi_next[-1] = 0.0
    assert np.allclose(f, GAMMA * phi_next - phi[:-1], rtol=0, atol=1e-12)


def _planner_episode(module, seed: int, **kwargs) -> tuple[list, dict, np.ndarray]:
    env = module.parallel_env(**kwargs)
    obs, _ = env.reset(seed=seed)
    planner = ScriptedPlanner(env)
    trace: list = [obs]
    infos: dict = {}
    while env.agents:
        actions = planner.act(obs)
        obs, _, _, _, infos = env.step(actions)
        trace.append((actions, obs))
    return trace, infos["leader"]["episode_metrics"], env.history.positions_array()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_planner_flies_v3_exactly_as_v2(seed):
    trace_v2, metrics_v2, pos_v2 = _planner_episode(urban_inspection_v2, seed)
    for kwargs in ({}, {"follower_shared_weight": 0.1}):
        trace_v3, metrics_v3, pos_v3 = _planner_episode(urban_inspection_v3, seed, **kwargs)
        assert _same(trace_v2, trace_v3) and np.array_equal(pos_v2, pos_v3)
        assert metrics_v2 == metrics_v3  # MCR, OAR, FKR, FT, end cause: the same metric definitions


def test_follower_max_gamma_and_the_settings_refused():
    w = urban_inspection_v3.REWARD_WEIGHTS
    assert w.max_gamma() == pytest.approx(0.9909)  # the team's (v1's weights)
    assert follower_max_gamma(w, 1.0) == pytest.approx(1 - 0.86 / 100)
    assert follower_max_gamma(w, 0.1) == pytest.approx(1 - 0.491 / 100)
    for s in (0.0, 0.1, 0.25, 1.0):
        assert follower_max_gamma(w, s) >= w.max_gamma() >= 0.99
    for bad in (1.5, -0.1, float("nan"), True):
        with pytest.raises(ValueError, match="follower_shared_weight"):
            urban_inspection_v3.parallel_env(follower_shared_weight=bad)
    with pytest.raises(ValueError, match="formation_shaping must be True or False"):
        urban_inspection_v3.parallel_env(formation_shaping="yes")
    with pytest.raises(ValueError, match="formation_shaping_weight"):
        urban_inspection_v3.parallel_env(formation_shaping_weight=-1.0)
    with pytest.raises(ValueError, match="formation_shaping needs"):  # a crash far out would collect 7.5 > 5
        urban_inspection_v3.parallel_env(reward_weights={"failure_penalty": 5.0})
    urban_inspection_v3.parallel_env(reward_weights={"failure_penalty": 5.0}, formation_shaping=False)


def test_v3_is_registered_beside_v2_with_v2s_hyperparameters():
    from pathlib import Path

    from pemaddpg_zoo import registry

    assert registry.ENVS["urban_inspection_v3"] == "urban_uav.urban_inspection_v3:parallel_env"
    assert registry.DEFAULT_ENV == "urban_inspection_v2"
    env = registry.make_env_fn("urban_inspection_v3", {"max_steps": 10, "follower_shared_weight": 0.1})()
    assert env.config.follower_shared_weight == 0.1 and env.config.max_steps == 10
    files = sorted((Path(__file__).parents[1] / "hyperparams").glob("*.yml"))
    with_v2 = [yaml.safe_load(p.read_text()) for p in files]
    with_v2 = [d for d in with_v2 if "urban_inspection_v2" in d]
    assert with_v2 and all(d["urban_inspection_v3"] == d["urban_inspection_v2"] for d in with_v2)
    assert asdict(urban_inspection_v3.REWARD_WEIGHTS) == asdict(urban_inspection_v2.REWARD_WEIGHTS)


@pytest.mark.parametrize("seed", [0, 3])
def test_leader_formation_weight_charges_the_leader_the_followers_mean_formation_term(seed):
    base = _rollout(urban_inspection_v3.parallel_env(), seed, bias=0.8)
    paid = _rollout(
        urban_inspection_v3.parallel_env(leader_formation_weight=1.0, leader_velocity_term=False), seed, bias=0.8
    )
    # Rewards do not act on the dynamics: the same episode, and only the leader's formation/velocity terms differ.
    assert _same(base["obs"], paid["obs"]) and len(base["rewards"]) == len(paid["rewards"])
    assert np.array_equal(base["rewards"][:, 1:], paid["rewards"][:, 1:])
    followers_mean = base["terms"][:, 1:, TERM["formation"]].mean(axis=1)
    assert np.abs(followers_mean).max() > 0.05  # the followers did leave the tolerance
    np.testing.assert_allclose(paid["terms"][:, 0, TERM["formation"]], followers_mean, rtol=1e-12, atol=1e-15)
    assert np.all(paid["terms"][:, 0, TERM["velocity"]] == 0.0) and np.any(base["terms"][:, 0, TERM["velocity"]] != 0)
    expected = base["rewards"][:, 0] - base["terms"][:, 0, TERM["velocity"]] + followers_mean
    np.testing.assert_allclose(paid["rewards"][:, 0], expected, rtol=1e-12, atol=1e-12)
    assert np.array_equal(base["terms"][:, 0, TERM["formation"]], np.zeros(len(base["rewards"])))  # v3's default


def test_leader_formation_weight_is_refused_where_crashing_would_pay_the_leader():
    from urban_uav.rewards import leader_max_gamma

    w = urban_inspection_v3.REWARD_WEIGHTS
    assert leader_max_gamma(w) == pytest.approx(w.max_gamma())
    assert leader_max_gamma(w, 1.0) == pytest.approx(1 - 1.06 / 100)
    assert leader_max_gamma(w, 1.0, leader_velocity_term=False) == pytest.approx(1 - 0.96 / 100)
    with pytest.raises(ValueError, match="leader_formation_weight=1.0 lowers the leader's max gamma to 0.9894"):
        urban_inspection_v3.parallel_env(leader_formation_weight=1.0)
    with pytest.raises(ValueError, match="leader_formation_weight must be a finite number >= 0"):
        urban_inspection_v3.parallel_env(leader_formation_weight=-0.5)
    with pytest.raises(ValueError, match="leader_velocity_term must be True or False"):
        urban_inspection_v3.parallel_env(leader_velocity_term=1)
    assert urban_inspection_v3.parallel_env(leader_formation_weight=0.5).config.leader_formation_weight == 0.5


def test_formation_error_observation_is_the_signed_error_over_three():
    env = urban_inspection_v3.parallel_env(formation_error_observation=True)
    plain = urban_inspection_v3.parallel_env()
    lay = env.obs_layout
    assert lay.obs_dim == plain.obs_layout.obs_dim + 1 and lay.formation == slice(lay.obs_dim - 1, lay.obs_dim)
    with_column, without = _rollout(env, 5, steps=120, bias=0.8), _rollout(plain, 5, steps=120, bias=0.8)
    assert np.array_equal(with_column["rewards"], without["rewards"])  # an observation only
    names = env.possible_agents
    for obs, obs_plain, distances in zip(with_column["obs"], without["obs"], with_column["distances"], strict=True):
        column = np.array([obs[a][-1] for a in names])
        error = (distances - 300.0) / 300.0
        expected = np.clip(np.concatenate(([error.mean()], error)) / 3.0, -1.0, 1.0)
        np.testing.assert_allclose(column, expected, atol=1e-6)
        assert all(np.array_equal(obs[a][:-1], obs_plain[a]) for a in names)  # the other columns unchanged
    assert np.abs(with_column["distances"] - 300).max() > 30  # the rollout did leave the tolerance
    with pytest.raises(ValueError, match="formation_error_observation must be True or False"):
        urban_inspection_v3.parallel_env(formation_error_observation="yes")
