"""v0 stays bit-identical: a seeded rollout's observations, rewards and states, recorded before v1 existed."""

import hashlib

import numpy as np

from urban_uav import ScriptedPlanner, urban_inspection_v0

# Recorded on commit 3e74963 (before urban_inspection_v1 and the new metric definitions).
ROLLOUT_SHA256 = "0b195fa4bdc5803ecfda6094ea17731999a28e82c9e9326490d1088bbba555f0"
SEED3_RETURNS = {"leader": 186.9286344255651, "follower_0": 69.53363724128747, "follower_1": 67.49826686739958}


def test_v0_mixed_rollout_hash_is_unchanged():
    # Planner actions with every third step random: crosses turns, climbs, and (for some seeds) failures.
    digest = hashlib.sha256()
    env = urban_inspection_v0.parallel_env(n_followers=3)
    planner = ScriptedPlanner(env)
    for seed in (0, 1, 2):
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        t = 0
        while env.agents and t < 150:
            acts = planner.act(obs)
            if t % 3 == 0:
                acts = {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in acts}
            obs, rewards, _, _, _ = env.step(acts)
            for a in env.possible_agents:
                if a in obs:
                    digest.update(np.asarray(obs[a], np.float32).tobytes())
                    digest.update(np.float64(rewards[a]).tobytes())
            digest.update(np.asarray(env.state(), np.float32).tobytes())
            t += 1
    assert digest.hexdigest() == ROLLOUT_SHA256


def test_v0_planner_episode_returns_are_unchanged():
    env = urban_inspection_v0.parallel_env()
    planner = ScriptedPlanner(env)
    obs, _ = env.reset(seed=3)
    returns = dict.fromkeys(env.possible_agents, 0.0)
    while env.agents:
        obs, rewards, _, _, infos = env.step(planner.act(obs))
        for a, r in rewards.items():
            returns[a] += r
    assert returns == SEED3_RETURNS  # exact: same floats, same order of additions
    m = infos["leader"]["episode_metrics"]
    assert m["FT"] == 226.0 and m["MCR"] == 1.0 and m["FD"] == 972.9059154414584
