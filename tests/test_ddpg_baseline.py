import numpy as np
import pytest
import torch as th
from _simple_spread import simple_spread
from stable_baselines3 import DDPG
from stable_baselines3.common.noise import NormalActionNoise

from sb3_pemaddpg.common.agents_as_envs import AgentsVecEnv, make_agents_vec_env
from sb3_pemaddpg.common.probe_envs import TargetProbeEnv
from sb3_pemaddpg.ddpg import make_ddpg_baseline


def test_ddpg_baseline_defaults_and_overrides():
    model = make_ddpg_baseline(TargetProbeEnv, n_copies=2, seed=0)
    assert isinstance(model.env.unwrapped, AgentsVecEnv) and model.env.num_envs == 4
    assert isinstance(model.action_noise, NormalActionNoise)
    np.testing.assert_allclose(model.action_noise._sigma, [0.2])
    assert model.learning_rate == 1e-4
    for net in (model.actor.mu, model.critic.qf0):
        assert [layer.out_features for layer in net if isinstance(layer, th.nn.Linear)] == [256, 256, 1]
    model = make_ddpg_baseline(TargetProbeEnv, learning_rate=3e-4, policy_kwargs=dict(net_arch=[8]), agent_id=True)
    assert model.learning_rate == 3e-4 and model.observation_space.shape == (2 + 2,)


@pytest.mark.slow
def test_ddpg_learns_the_agent_id_probe():
    # One policy shared by both agents: it must read the id in the observation to hit -0.5 and 0.5.
    model = make_ddpg_baseline(TargetProbeEnv, seed=0)
    model.learn(2_000)
    env = make_agents_vec_env(TargetProbeEnv)
    actions, _ = model.predict(env.reset(), deterministic=True)
    np.testing.assert_allclose(actions.flatten(), [-0.5, 0.5], atol=0.1)
    # The per-agent episode infos reach SB3's logging buffer.
    assert len(model.ep_info_buffer) > 0 and all(info["l"] == 1 for info in model.ep_info_buffer)


def test_ddpg_trains_on_simple_spread_and_round_trips(tmp_path):
    model = make_ddpg_baseline(
        simple_spread, n_copies=2, seed=0, learning_starts=50, policy_kwargs=dict(net_arch=[32, 32])
    )
    model.learn(300)
    # 300 steps over 6 sub-envs: 2 episodes of 25 steps for each agent.
    assert model.num_timesteps == 300 and len(model.ep_info_buffer) == 12
    assert model.replay_buffer.size() == 50 and model.replay_buffer.n_envs == 6
    env = make_agents_vec_env(simple_spread, n_copies=2, seed=5)
    obs = env.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (6, 5) and ((actions >= 0) & (actions <= 1)).all()
    model.save(tmp_path / "ddpg")
    loaded = DDPG.load(tmp_path / "ddpg", env=env)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], actions)
