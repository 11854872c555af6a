"""``model.policy.save()`` / ``Policy.load()`` for every policy we ship: the loaded policy acts the same."""

import numpy as np
import pytest
import torch as th

from sb3_pemaddpg import MADDPG, MAPPO, PEMADDPG
from sb3_pemaddpg.common.probe_envs import TargetActionProbe, TargetProbeEnv
from sb3_pemaddpg.ddpg import make_ddpg_baseline

SMALL = dict(net_arch=[8, 8])


def build(name: str):
    if name == "PEMADDPG":
        return PEMADDPG(TargetActionProbe(n_agents=2, obs_dim=3), policy_kwargs=SMALL, learning_rate=lambda p: p)
    if name == "MADDPG":
        return MADDPG(TargetActionProbe(n_agents=2, obs_dim=3), policy_kwargs=SMALL)
    if name == "MADDPG-twin":
        return MADDPG(TargetActionProbe(n_agents=2, obs_dim=3), policy_kwargs=SMALL, twin_critics=True)
    if name == "MAPPO":
        return MAPPO(TargetProbeEnv(), n_steps=8, policy_kwargs=SMALL)
    return make_ddpg_baseline(TargetProbeEnv, policy_kwargs=SMALL)


@pytest.mark.parametrize("name", ["PEMADDPG", "MADDPG", "MADDPG-twin", "MAPPO", "DDPG"])
def test_a_saved_policy_loads_and_acts_the_same(name, tmp_path):
    model = build(name)
    model.policy.save(tmp_path / "policy.pth")
    loaded = type(model.policy).load(tmp_path / "policy.pth", device="cpu")
    assert type(loaded) is type(model.policy)
    obs = np.stack([model.observation_space.sample() for _ in range(5)])
    expected, _ = model.policy.predict(obs, deterministic=True)
    got, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(got, expected)
    for key, value in model.policy.state_dict().items():
        assert th.equal(loaded.state_dict()[key], value), key
