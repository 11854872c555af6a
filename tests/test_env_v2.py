"""Task v2: v1 with the speed command and the closing formation cost as defaults, nothing else changed."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from urban_uav import urban_inspection_v1, urban_inspection_v2


def _rollout(env, seed: int, steps: int = 150) -> list:
    """Observations and rewards of one seeded episode under seeded random actions."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    for _ in range(steps):
        if not env.agents:
            break
        actions = {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in env.agents}
        obs, rewards, _, _, _ = env.step(actions)
        trace.append((obs, rewards))
    return trace


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return np.array_equal(a, b)


def test_v2_api_name_and_settings():
    parallel_api_test(urban_inspection_v2.parallel_env(), num_cycles=100)
    env = urban_inspection_v2.parallel_env(reward_weights={"velocity": 0.3})
    assert env.metadata["name"] == "urban_inspection_v2"
    assert env.config.speed_control == "speed" and env.config.formation_cost == "closing"
    assert env.config.altitude_control == "altitude" and env.config.relative_scale == 100.0  # v1's
    assert env.weights.velocity == 0.3 and env.weights.team == urban_inspection_v1.REWARD_WEIGHTS.team
    # v1 is unchanged by v2's existence.
    assert urban_inspection_v1.parallel_env().config.speed_control == "acceleration"
    assert urban_inspection_v1.parallel_env().config.formation_cost == "capped"


@pytest.mark.parametrize("seed", [0, 3])
def test_v2_is_v1_with_its_two_settings_bit_for_bit(seed):
    v2 = _rollout(urban_inspection_v2.parallel_env(), seed)
    v1_with = _rollout(urban_inspection_v1.parallel_env(speed_control="speed", formation_cost="closing"), seed)
    v1 = _rollout(urban_inspection_v1.parallel_env(), seed)
    v2_back = _rollout(urban_inspection_v2.parallel_env(speed_control="acceleration", formation_cost="capped"), seed)
    assert len(v2) == len(v1_with) and all(_same(a, b) for a, b in zip(v2, v1_with, strict=True))
    assert len(v1) == len(v2_back) and all(_same(a, b) for a, b in zip(v1, v2_back, strict=True))
    assert not all(_same(a, b) for a, b in zip(v2, v1, strict=False))  # the settings do change the task
