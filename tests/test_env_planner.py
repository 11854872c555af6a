"""The scripted planner: reaches the target, uses only observations, SB3-style predict."""

import numpy as np
import pytest

from urban_uav import (
    EnvConfig,
    ScriptedPlanner,
    aggregate_metrics,
    urban_inspection_v0,
    urban_inspection_v1,
    urban_inspection_v2,
)


@pytest.mark.slow
@pytest.mark.parametrize(
    "task, settings",
    [
        (urban_inspection_v0, {}),
        (urban_inspection_v1, {}),
        (urban_inspection_v1, {"speed_control": "speed"}),
        (urban_inspection_v2, {}),
    ],
)
def test_planner_mission_completion_on_seeded_episodes(task, settings):
    # 100 seeded episodes are measured by `python zoo/benchmarks/bench_env.py --planner 100` (v0: 93 %, v1: 91 %); the
    # test plays 12.
    env = task.parallel_env(**settings)
    planner = ScriptedPlanner(env)
    results = []
    for seed in range(12):
        obs, _ = env.reset(seed=seed)
        while env.agents:
            obs, _, _, _, infos = env.step(planner.act(obs))
        results.append(infos["leader"]["episode_metrics"])
    agg = aggregate_metrics(results)
    assert agg["MCR"] >= 80.0 and agg["OAR"] >= 90.0 and agg["BVR"] == 0.0, agg


@pytest.mark.parametrize("n_followers", [1, 4, 8])
def test_planner_scales_with_the_swarm(n_followers):
    env = urban_inspection_v0.parallel_env(n_followers=n_followers, n_buildings=0)
    planner = ScriptedPlanner(env)
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, _, _, _, infos = env.step(planner.act(obs))
    m = infos["leader"]["episode_metrics"]
    assert m["end_cause"] == "success" and m["FKR"] > 0.9


def test_predict_shapes_and_agreement_with_act():
    env = urban_inspection_v0.parallel_env()
    planner = ScriptedPlanner(env.config)  # from the settings alone
    obs, _ = env.reset(seed=0)
    stacked = np.stack([obs[a] for a in env.possible_agents])
    actions, state = planner.predict(stacked)
    assert state is None and actions.shape == (3, 3) and actions.dtype == np.float32
    assert np.all(np.abs(actions) <= 1.0)
    by_agent = planner.act(obs)
    assert np.allclose(actions, np.stack([by_agent[a] for a in env.possible_agents]))
    batch, _ = planner.predict(np.stack([stacked, stacked]), episode_start=np.ones(2, bool))
    assert batch.shape == (2, 3, 3) and np.allclose(batch[1], actions)
    with pytest.raises(ValueError, match="observation"):
        planner.predict(np.zeros((3, 7)))


def test_planner_depends_only_on_observations():
    env = urban_inspection_v0.parallel_env()
    planner = ScriptedPlanner({"n_followers": 2})
    assert isinstance(planner.config, EnvConfig)
    obs, _ = env.reset(seed=4)
    before = planner.act(obs)
    env.reset(seed=9)  # the env moves on; the same observations give the same actions
    after = planner.act(obs)
    assert all(np.array_equal(before[a], after[a]) for a in before)


@pytest.mark.slow
def test_planner_flies_the_same_paths_with_the_speed_command():
    # Its speed law (an acceleration of (goal - v) / 2 within the bound) is what SpeedHold's gain 0.5 does with
    # the goal as the command; only the float32 rounding of the actions differs.
    for seed in (1, 2, 3):
        paths = []
        for control in ("acceleration", "speed"):
            env = urban_inspection_v1.parallel_env(speed_control=control)
            planner = ScriptedPlanner(env)
            obs, _ = env.reset(seed=seed)
            while env.agents:
                obs, _, _, _, infos = env.step(planner.act(obs))
            assert infos["leader"]["is_success"]
            paths.append(env.history.positions_array())
        assert len(paths[0]) == len(paths[1]) and np.abs(paths[0] - paths[1]).max() < 1.0
