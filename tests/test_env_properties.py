"""Property test: observations and rewards stay finite and in their spaces under random actions."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from urban_uav import urban_inspection_v0

ENV = urban_inspection_v0.parallel_env(n_followers=3)


@pytest.mark.slow
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), action_seed=st.integers(0, 2**31 - 1), extreme=st.booleans())
def test_no_nan_or_inf_under_random_actions(seed, action_seed, extreme):
    rng = np.random.default_rng(action_seed)
    obs, _ = ENV.reset(seed=seed)
    space = ENV.observation_space("leader")
    for _ in range(120):
        if extreme:  # bang-bang actions, beyond the box too (they are clipped)
            acts = {a: rng.choice([-3.0, -1.0, 1.0, 3.0], size=3).astype(np.float32) for a in ENV.agents}
        else:
            acts = {a: rng.uniform(-1, 1, 3).astype(np.float32) for a in ENV.agents}
        obs, rewards, _, _, infos = ENV.step(acts)
        for a in obs:
            assert np.all(np.isfinite(obs[a])) and space.contains(obs[a])
            assert np.isfinite(rewards[a])
            assert all(np.isfinite(v) for v in infos[a]["reward_terms"].values())
        state = ENV.state()
        assert np.all(np.isfinite(state)) and ENV.state_space.contains(state)
        if not ENV.agents:
            break
