import gymnasium as gym
import numpy as np
import pytest
import torch as th
from _simple_spread import simple_spread
from pettingzoo.utils.conversions import parallel_to_aec

from sb3_pemaddpg.common.agents_as_envs import make_agents_vec_env
from sb3_pemaddpg.common.probe_envs import CountingProbeEnv, TargetProbeEnv
from sb3_pemaddpg.mappo import MAPPO, MAPPOPolicy, ValueNormalizer


def _counting_env(**kwargs):
    return make_agents_vec_env(
        lambda: CountingProbeEnv(max_steps=10, terminate_at=4), agent_id=True, global_state=True, **kwargs
    )


def _true_values_at_reset(gamma: float = 0.99) -> np.ndarray:
    # CountingProbeEnv, terminating at step 4: agent i gets 10 i + t (+ its action, in [-1, 1]) at step t.
    return np.array([sum(gamma ** (t - 1) * (10 * i + t) for t in range(1, 5)) for i in range(3)])


def test_actor_sees_local_obs_and_id_only():
    env = _counting_env()
    model = MAPPO(env, n_steps=8, seed=0)
    assert isinstance(model.policy, MAPPOPolicy)
    # [local obs (3), one-hot id (3), state (2)]
    assert model.policy.actor_obs_dim == 6
    obs = th.as_tensor(env.reset())
    changed_state, changed_id = obs.clone(), obs.clone()
    changed_state[:, 6:] += th.randn(obs.shape[0], 2) * 5
    changed_id[:, 3:6] = changed_id[:, 3:6].flip(0)
    with th.no_grad():
        dist = model.policy.get_distribution(obs).distribution
        dist_state = model.policy.get_distribution(changed_state).distribution
        dist_id = model.policy.get_distribution(changed_id).distribution
        values, values_state = model.policy.predict_values(obs), model.policy.predict_values(changed_state)
    th.testing.assert_close(dist.mean, dist_state.mean)
    th.testing.assert_close(dist.stddev, dist_state.stddev)
    assert not th.allclose(dist.mean, dist_id.mean)
    # The centralized critic does read the state.
    assert not th.allclose(values, values_state)


def test_value_normalizer_statistics():
    normalizer = ValueNormalizer()
    values = th.tensor([1.0, 2.0, 3.0])
    # The identity before any update.
    th.testing.assert_close(normalizer.normalize(values), values)
    normalizer.update(th.tensor([10.0, 20.0, 30.0, 40.0]))
    mean, std = normalizer.mean_std()
    th.testing.assert_close(mean, th.tensor(25.0))
    th.testing.assert_close(std, th.tensor(np.sqrt(125.0), dtype=th.float32))
    th.testing.assert_close(normalizer.denormalize(normalizer.normalize(values)), values)


def test_train_normalizes_the_value_targets():
    env = _counting_env(seed=0)
    model = MAPPO(env, n_steps=16, seed=0)
    # One rollout, then one update: the statistics are those of the rollout's returns.
    model.learn(16 * env.num_envs)
    normalizer = model.policy.value_normalizer
    mean, std = normalizer.mean_std()
    assert mean.item() > 5 and std.item() > 5  # returns of this probe are in the tens
    # The buffer the loss read holds the normalized targets.
    normalized_returns = model.rollout_buffer.returns
    assert abs(normalized_returns.mean()) < 1e-4 and abs(normalized_returns.std() - 1) < 1e-3


@pytest.mark.slow
def test_value_normalization_lets_the_critic_reach_the_return_scale():
    env = _counting_env(seed=0)
    model = MAPPO(env, n_steps=100, n_epochs=10, seed=0)
    model.learn(6_000)
    obs = th.as_tensor(env.reset())
    with th.no_grad():
        values = model.policy.predict_values(obs).flatten().numpy()
        raw_values = model.policy.evaluate_actions(obs, th.zeros(3, 2))[0].flatten().numpy()
    # The actions add at most +-4 to a return.
    np.testing.assert_allclose(values, _true_values_at_reset(), atol=8)
    # The critic itself works in the normalized scale.
    assert np.abs(raw_values).max() < 4

    # Without it the clipped value updates crawl towards returns of ~90.
    env = _counting_env(seed=0)
    plain = MAPPO(env, n_steps=100, n_epochs=10, seed=0, normalize_value=False)
    plain.learn(6_000)
    mean, std = plain.policy.value_normalizer.mean_std()
    assert mean.item() == 0 and std.item() == 1
    with th.no_grad():
        plain_values = plain.policy.predict_values(th.as_tensor(env.reset())).flatten().numpy()
    true_values = _true_values_at_reset()
    assert np.abs(plain_values - true_values).max() > 2 * np.abs(values - true_values).max()


@pytest.mark.slow
def test_mappo_learns_the_agent_id_probe():
    # Only a policy that reads the agent id can put each agent on its own target (-0.5, 0.5).
    model = MAPPO(TargetProbeEnv(), n_steps=100, n_epochs=10, seed=0, policy_kwargs=dict(log_std_init=-1.0))
    model.learn(5_000)
    env = make_agents_vec_env(TargetProbeEnv, agent_id=True, global_state=True)
    actions, _ = model.predict(env.reset(), deterministic=True)
    np.testing.assert_allclose(actions.flatten(), [-0.5, 0.5], atol=0.1)
    assert np.mean([info["r"] for info in model.ep_info_buffer]) > -0.2


def test_mappo_trains_on_simple_spread_and_round_trips(tmp_path):
    env = make_agents_vec_env(simple_spread, n_copies=2, agent_id=True, global_state=True, seed=1)
    model = MAPPO(env, n_steps=25, seed=0)
    model.learn(300)
    assert model.num_timesteps >= 300 and len(model.ep_info_buffer) > 0
    obs = env.reset()
    actions, _ = model.predict(obs, deterministic=True)
    assert actions.shape == (6, 5) and ((actions >= 0) & (actions <= 1)).all()

    model.save(tmp_path / "mappo")
    loaded = MAPPO.load(tmp_path / "mappo", env=env)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], actions)
    assert loaded.policy.actor_obs_dim == model.policy.actor_obs_dim == 18 + 3
    normalizer, loaded_normalizer = model.policy.value_normalizer, loaded.policy.value_normalizer
    th.testing.assert_close(loaded_normalizer.mean_std(), normalizer.mean_std())
    assert normalizer.debiasing_term.item() > 0
    loaded.learn(150, reset_num_timesteps=False)


def test_mappo_accepts_a_parallel_env_positionally():
    model = MAPPO(TargetProbeEnv(), n_steps=4)
    assert model.env.num_envs == 2 and model.observation_space.shape == (2 + 2 + 1,)
    assert model.batch_size == 4  # the rollout (4 steps x 2 agents) in 2 minibatches
    assert MAPPO("MlpPolicy", TargetProbeEnv(), n_steps=4).policy.actor_obs_dim == 4


def test_mappo_bad_env_errors():
    with pytest.raises(ValueError, match="agent_id=True, global_state=True"):
        MAPPO("MlpPolicy", make_agents_vec_env(TargetProbeEnv))
    with pytest.raises(TypeError, match="aec_to_parallel"):
        MAPPO("MlpPolicy", parallel_to_aec(TargetProbeEnv()))
    with pytest.raises(TypeError, match="Use SB3's PPO"):
        MAPPO("MlpPolicy", gym.make("Pendulum-v1"))
    with pytest.raises(ValueError, match="needs an env"):
        MAPPO("MlpPolicy")
    with pytest.raises(ValueError, match="actor_obs_dim"):
        MAPPO(TargetProbeEnv(), n_steps=4, policy_kwargs=dict(actor_obs_dim=99))
