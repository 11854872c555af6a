"""PettingZoo API conformance, spaces, infos and configuration errors of the urban inspection env."""

import subprocess
import sys

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

import urban_uav
from urban_uav import END_CAUSES, END_DETAILS, TERM_NAMES, RewardWeights, UAVLimits, urban_inspection_v0


def test_parallel_api():
    parallel_api_test(urban_inspection_v0.parallel_env(), num_cycles=300)


def test_parallel_seed():
    parallel_seed_test(lambda: urban_inspection_v0.parallel_env(n_followers=3), num_cycles=100)


def test_aec_api():
    api_test(urban_inspection_v0.env(), num_cycles=200)


@pytest.mark.parametrize("n_followers", [1, 2, 8])
def test_agents_and_spaces(n_followers):
    env = urban_inspection_v0.parallel_env(n_followers=n_followers)
    assert env.possible_agents == ["leader"] + [f"follower_{i}" for i in range(n_followers)]
    dims = {env.observation_space(a).shape for a in env.possible_agents}
    assert len(dims) == 1
    dim = env.obs_layout.obs_dim
    assert dim == 7 + 11 + 7 * 8 + 24 + 6 + 1  # the size does not depend on the swarm
    for a in env.possible_agents:
        assert env.observation_space(a) == env.observation_space("leader")
        assert env.observation_space(a).dtype == np.float32
        assert env.action_space(a).shape == (3,)
        assert np.all(env.action_space(a).low == -1) and np.all(env.action_space(a).high == 1)
    obs, infos = env.reset(seed=1)
    assert set(obs) == set(env.possible_agents) == set(infos)
    for o in obs.values():
        assert o.shape == (dim,) and o.dtype == np.float32 and env.observation_space("leader").contains(o)
    state = env.state()
    assert state.dtype == np.float32 and state.shape == env.state_space.shape == (8 * (n_followers + 1) + 3,)
    assert env.state_space.contains(state)


def test_role_flag_and_reference_block():
    env = urban_inspection_v0.parallel_env(n_followers=2)
    obs, _ = env.reset(seed=3)
    lay = env.obs_layout
    assert obs["leader"][lay.role][0] == 1.0 and obs["follower_0"][lay.role][0] == -1.0
    ref = obs["follower_0"][lay.ref]
    # A follower spawns in its slot: the slot vector is (close to) zero, the leader 300 m away.
    assert np.allclose(ref[4:8], 0.0, atol=1e-6)
    assert ref[3] * max(env.config.area_size) == pytest.approx(300.0, rel=1e-5)
    # The leader's target distance matches the geometry.
    d = np.linalg.norm(env.scenario.target - env.scenario.start) / max(env.config.area_size)
    assert obs["leader"][lay.ref][3] == pytest.approx(d, rel=1e-5)
    # Neighbour masks: every other UAV present, padding zero.
    nb = obs["leader"][lay.neighbors].reshape(8, 7)
    assert nb[:2, 6].tolist() == [1.0, 1.0] and np.all(nb[2:] == 0.0)


def test_infos_every_step_and_at_the_end():
    env = urban_inspection_v0.parallel_env(max_steps=5)
    env.reset(seed=0)
    for t in range(5):
        actions = {a: np.zeros(3, np.float32) for a in env.agents}
        obs, rewards, terms, truncs, infos = env.step(actions)
        for a in env.possible_agents:
            assert set(infos[a]["reward_terms"]) == set(TERM_NAMES)
            assert sum(infos[a]["reward_terms"].values()) == pytest.approx(rewards[a])
        if t < 4:
            assert "episode_metrics" not in infos["leader"] and env.agents
    assert all(truncs.values()) and not any(terms.values()) and env.agents == []
    for a in env.possible_agents:
        assert infos[a]["is_success"] is False
        m = infos[a]["episode_metrics"]
        assert set(m) == {"MCR", "OAR", "BVR", "FKR", "FT", "FD", "EP", "end_cause", "end_detail", "end_agents"}
        assert m["end_cause"] == "timeout" and m["end_cause"] in END_CAUSES and m["FT"] == 5
        assert m["end_detail"] == infos[a]["end_detail"] == "" and m["end_detail"] in END_DETAILS["timeout"]
        assert infos[a]["end_agents"] == () and m["end_agents"] == ""
    with pytest.raises(RuntimeError):
        env.step(actions)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_raise_naming_the_agent(bad):
    env = urban_inspection_v0.parallel_env()
    env.reset(seed=0)
    actions = {a: np.zeros(3, np.float32) for a in env.agents}
    actions["follower_1"] = np.array([0.0, bad, 0.0], np.float32)
    with pytest.raises(ValueError, match=r"non-finite action.*follower_1.*finite numbers in \[-1, 1\]"):
        env.step(actions)
    stacked = np.zeros((3, 3))
    stacked[0, 2] = bad
    with pytest.raises(ValueError, match="leader"):
        env.step_arrays(stacked)
    obs, *_ = env.step({a: np.zeros(3, np.float32) for a in env.agents})  # the env is still usable
    assert all(np.isfinite(o).all() for o in obs.values())


def test_wrong_action_shape_raises():
    env = urban_inspection_v0.parallel_env()
    env.reset(seed=0)
    actions = {a: np.zeros(3, np.float32) for a in env.agents}
    actions["follower_1"] = np.zeros(2, np.float32)
    with pytest.raises(ValueError, match="follower_1"):
        env.step(actions)
    with pytest.raises(ValueError, match="missing"):
        env.step({"leader": np.zeros(3)})
    with pytest.raises(ValueError, match="shape"):
        env.step_arrays(np.zeros((2, 3)))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n_followers": 0}, "n_followers"),
        ({"n_followers": 9}, "n_followers"),  # 1..8 is the documented, tested range
        ({"altitude_control": "rate"}, "altitude_control"),
        ({"altitude_command": (10.0, 190.0)}, "altitude_command"),
        ({"altitude_gain": 3.0}, "altitude_gain"),  # gain * dt > 1 overshoots
        ({"relative_scale": 0.0}, "relative_scale"),
        ({"progress_shaping": "exact"}, "progress_shaping"),
        ({"shaping_gamma": 1.5}, "shaping_gamma"),
        ({"progress_shaping": "potential"}, "failure_penalty"),  # v0's target weight 1: a crash could pay
        ({"n_buildings": -1}, "n_buildings"),
        ({"n_buildings": 400}, "n_buildings"),
        ({"dt": -0.5}, "dt"),
        ({"limits": {"v_max": -1.0}}, "v_max"),
        ({"limits": {"leader_accel": 0.0}}, "leader_accel"),
        ({"limits": {"warp": 1.0}}, "limits"),
        ({"theta_max": -0.1}, "theta_max"),
        ({"target_radius": 0.0}, "target_radius"),
        ({"layout": "grid"}, "layout"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"altitude_range": (200.0, 20.0)}, "altitude_range"),
        ({"building_footprint": (80.0, 5000.0)}, "building_footprint"),
        ({"reward_weights": {"velocity": -1.0}}, "velocity"),
        ({"reward_weights": {"speed": 1.0}}, "reward_weights"),
        ({"max_neighbors": 0}, "max_neighbors"),
        ({"n_followrs": 2}, "n_followrs"),
    ],
)
def test_bad_configuration_names_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        env = urban_inspection_v0.parallel_env(**kwargs)
        env.reset(seed=0)


def test_settings_objects_and_dicts_are_equivalent():
    a = urban_inspection_v0.parallel_env(reward_weights=RewardWeights(velocity=0.25), limits=UAVLimits(v_max=15.0))
    b = urban_inspection_v0.parallel_env(reward_weights={"velocity": 0.25}, limits={"v_max": 15.0})
    assert a.config == b.config
    assert urban_inspection_v0.parallel_env(theta_max=0.3).limits.theta_max == 0.3


def test_core_imports_without_torch_matplotlib_or_algorithm():
    code = (
        "import sys, urban_uav; env = urban_uav.urban_inspection_v0.parallel_env(); env.reset(seed=0);"
        "bad = [m for m in ('torch', 'matplotlib', 'stable_baselines3', 'sb3_pemaddpg') if m in sys.modules];"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_public_api():
    names = ("UrbanInspectionEnv", "ScriptedPlanner", "aggregate_metrics", "RewardWeights")
    for name in names:
        assert hasattr(urban_uav, name)
    assert urban_inspection_v0.UrbanInspectionEnv is urban_uav.UrbanInspectionEnv
