"""PE-MADDPG / MADDPG end to end: probes with known values, SB3's surface, bad input."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from pettingzoo.utils.conversions import parallel_to_aec
from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_pemaddpg import MADDPG, PEMADDPG, PrioritizedMultiAgentReplayBuffer, make_stacked_vec_env
from sb3_pemaddpg.common.buffers import MultiAgentReplayBuffer
from sb3_pemaddpg.common.probe_envs import CooperativeProbe, DiscountProbe, FixedOutcomeProbe, TargetActionProbe

# Small, fast learners for the probes.
FAST = dict(
    learning_rate=1e-3,
    critic_learning_rate=2e-3,
    batch_size=64,
    learning_starts=256,
    buffer_size=5_000,
    tau=0.05,
    policy_kwargs=dict(net_arch=[64, 64], embed_dim=16, n_heads=2, weights_init_std=None),
    device="cpu",
)


def random_inputs(env, n=256, seed=0):
    rng = np.random.default_rng(seed)
    n_agents = len(env.possible_agents)
    obs = th.as_tensor(rng.uniform(-1, 1, (n, n_agents, env.obs_dim)), dtype=th.float32)
    actions = th.as_tensor(rng.uniform(-1, 1, (n, n_agents, env.act_dim)), dtype=th.float32)
    return obs, actions


@pytest.mark.slow
@pytest.mark.parametrize("algo", [PEMADDPG, MADDPG])
def test_probe_critic_learns_known_values_and_actors_learn_the_optimum(algo):
    env = TargetActionProbe(n_agents=2, obs_dim=3)
    model = algo(env, seed=0, **FAST).learn(2500)
    obs, actions = random_inputs(env)
    with th.no_grad():
        q = model.critic(obs, actions).numpy()
        best = model.actor(obs).numpy()
    targets = np.stack([env.targets(o) for o in obs.numpy()])  # (n, agents, 1)
    true_q = -((actions.numpy() - targets) ** 2).sum(-1)
    assert np.abs(q - true_q).mean() < 0.1, np.abs(q - true_q).mean()
    assert np.abs(best - targets).mean() < 0.1, np.abs(best - targets).mean()


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["AttentionPolicy", "MlpPolicy"])
def test_cooperative_probe_needs_the_other_agents_action(policy):
    env = CooperativeProbe(obs_dim=2)
    model = MADDPG(policy, env, seed=1, **FAST).learn(2500)
    obs, actions = random_inputs(env, seed=1)
    with th.no_grad():
        q = model.critic(obs, actions).numpy()
        best = model.actor(obs).numpy()
    true_q = -((actions.numpy()[:, :, 0].sum(1) - 0.5) ** 2)
    # a critic blind to the partner's action cannot get below the variance of that action's effect (~0.33)
    assert np.abs(q - true_q[:, None]).mean() < 0.1
    assert np.abs(best[:, :, 0].sum(1) - 0.5).mean() < 0.1


@pytest.mark.slow
def test_discount_probe_bootstraps_through_non_terminal_steps():
    env = DiscountProbe(n_agents=2, obs_dim=2)
    model = PEMADDPG(env, seed=0, gamma=0.9, **FAST).learn(2000)
    obs = th.zeros(2, 2, 2)
    obs[0, :, 0], obs[1, :, 0] = -1.0, 1.0
    with th.no_grad():
        q = model.critic(obs, th.zeros(2, 2, 1)).numpy()
    np.testing.assert_allclose(q[0], 0.9, atol=0.08)  # first step: gamma * 1
    np.testing.assert_allclose(q[1], 1.0, atol=0.08)  # last step: the reward, then terminal


def test_timeouts_are_not_treated_as_terminal():
    env = FixedOutcomeProbe(truncate=True, episode_length=3)
    model = MADDPG(env, seed=0, **FAST)
    model.learn(30)
    buffer = model.replay_buffer
    n = buffer.pos
    assert buffer.dones[:n].sum() == 10 and np.all(buffer.timeouts[:n] == buffer.dones[:n])
    assert th.all(buffer.sample(32).dones == 0)


@pytest.mark.slow
def test_third_party_mpe2_env_trains_with_rescaled_actions():
    from mpe2 import simple_spread_v4

    env = simple_spread_v4.parallel_env(N=3, continuous_actions=True, max_cycles=25)
    model = PEMADDPG(env, seed=0, **{**FAST, "learning_starts": 200})
    model.learn(2000)
    assert model.num_timesteps == 2000 and model._n_updates > 1500
    stored = model.replay_buffer.actions[: model.replay_buffer.pos]
    assert stored.min() < -0.9 and stored.max() > 0.9  # buffer holds actions scaled to [-1, 1]
    obs, _ = env.reset(seed=3)
    actions, _ = model.predict(obs)
    for agent, action in actions.items():
        assert env.action_space(agent).contains(action)  # predict maps back to mpe2's [0, 1]
    assert all(np.isfinite(p.detach()).all() for p in model.policy.parameters())


def test_predict_takes_dicts_and_stacked_arrays():
    env = TargetActionProbe(n_agents=3, obs_dim=3)
    model = PEMADDPG(env, seed=0, **FAST)
    obs, _ = env.reset(seed=0)
    dict_actions, _ = model.predict(obs, deterministic=True)
    stacked = np.stack([obs[a] for a in env.possible_agents])
    stacked_actions, _ = model.predict(stacked, deterministic=True)
    assert stacked_actions.shape == (3, 1)
    for i, agent in enumerate(env.possible_agents):
        np.testing.assert_allclose(dict_actions[agent], stacked_actions[i])
    batched, _ = model.predict(np.stack([stacked, stacked]))
    assert batched.shape == (2, 3, 1)
    per_env = {a: np.stack([obs[a], obs[a]]) for a in env.possible_agents}
    assert model.predict(per_env)[0]["agent_0"].shape == (2, 1)
    with pytest.raises(ValueError, match="agents"):
        model.predict({"agent_0": obs["agent_0"]})


@pytest.mark.slow
@pytest.mark.parametrize("algo", [PEMADDPG, MADDPG])
def test_save_load_round_trip_gives_identical_actions_and_state(algo, tmp_path):
    env = TargetActionProbe(n_agents=2, obs_dim=3)
    model = algo(env, seed=0, **FAST).learn(400)
    model.exploration_noise.sigma = 0.33
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    loaded = algo.load(tmp_path / "model", env=TargetActionProbe(n_agents=2, obs_dim=3))
    obs = np.random.default_rng(0).uniform(-1, 1, (16, 2, 3)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    assert loaded.exploration_noise.sigma == 0.33
    assert type(loaded.policy) is type(model.policy) and loaded.prioritized_replay == model.prioritized_replay
    for name in ("actor", "critic"):
        saved = getattr(model, name).optimizer.state_dict()["state"]
        restored = getattr(loaded, name).optimizer.state_dict()["state"]
        th.testing.assert_close(saved[0]["exp_avg"], restored[0]["exp_avg"])
    for online, target in ((model.critic_target, loaded.critic_target), (model.actor_target, loaded.actor_target)):
        for p, q in zip(online.parameters(), target.parameters()):
            th.testing.assert_close(p, q)
    loaded.load_replay_buffer(tmp_path / "buffer")
    assert isinstance(loaded.replay_buffer, type(model.replay_buffer))
    if isinstance(model.replay_buffer, PrioritizedMultiAgentReplayBuffer):
        np.testing.assert_array_equal(loaded.replay_buffer.tree.tree, model.replay_buffer.tree.tree)
        assert loaded.replay_buffer.max_priority == model.replay_buffer.max_priority
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded.num_timesteps == 500


@pytest.mark.slow
def test_same_seed_gives_identical_weights():
    def train(seed):
        model = PEMADDPG(TargetActionProbe(n_agents=2, obs_dim=3), seed=seed, **{**FAST, "learning_starts": 64})
        model.learn(300)
        return th.cat([p.detach().flatten() for p in model.policy.parameters()])

    first, second, other = train(3), train(3), train(4)
    th.testing.assert_close(first, second, rtol=0, atol=0)
    assert not th.equal(first, other)


@pytest.mark.slow
def test_priorities_move_during_training_and_beta_reaches_one():
    model = PEMADDPG(TargetActionProbe(n_agents=2, obs_dim=3), seed=0, **{**FAST, "learning_starts": 64})
    model.learn(600)
    buffer = model.replay_buffer
    leaves = buffer.tree[np.arange(buffer.pos)]
    assert len(np.unique(leaves)) > 100  # priorities no longer all at the initial max
    assert buffer.beta == pytest.approx(1.0, abs=0.01)


def test_adaptive_noise_falls_on_success_and_rises_on_failure_within_bounds():
    kwargs = {**FAST, "learning_starts": 10}
    succeeding = PEMADDPG(FixedOutcomeProbe(success=True), seed=0, **kwargs).learn(50)  # 10 episodes
    assert succeeding.exploration_noise.sigma == pytest.approx(0.02)  # 0.2 - 10 x 0.02, at the floor
    failing = PEMADDPG(FixedOutcomeProbe(success=False), seed=0, noise_sigma_step=0.05, **kwargs).learn(50)
    assert failing.exploration_noise.sigma == pytest.approx(0.5)  # 0.2 + 10 x 0.05 capped at 0.5
    fixed = MADDPG(FixedOutcomeProbe(success=False), seed=0, **kwargs).learn(50)
    assert fixed.exploration_noise.sigma == pytest.approx(0.2)


def test_one_sigma_for_all_env_copies_survives_a_second_learn():
    env = make_stacked_vec_env(lambda: FixedOutcomeProbe(success=False), n_envs=2, seed=0)
    model = PEMADDPG(env, seed=0, noise_sigma=0.1, noise_sigma_step=0.01, **{**FAST, "learning_starts": 10})
    model.learn(20)  # 20 steps over 2 copies, 5 steps per episode: 4 failed episodes
    assert model.exploration_noise.sigma == pytest.approx(0.14)
    model.learn(10)  # learn() resets SB3's noise objects, never ours: 2 more episodes
    assert model.exploration_noise.sigma == pytest.approx(0.16)


def test_the_adapted_sigma_is_the_one_used_to_act():
    model = PEMADDPG(TargetActionProbe(n_agents=2, obs_dim=3), seed=0, **{**FAST, "learning_starts": 0})
    model._setup_learn(1000)
    model.exploration_noise.sigma = 0.07
    deltas = []
    for _ in range(300):
        deterministic, _ = model.predict(model._last_obs, deterministic=True)
        _, buffer_action = model._sample_action(0, None, 1)
        deltas.append(buffer_action - model.policy.scale_action(deterministic))
    deltas = np.concatenate(deltas).ravel()
    deltas = deltas[np.abs(deltas) < 0.5]  # away from the clipping at +-1
    assert np.std(deltas) == pytest.approx(0.07, rel=0.15)


def test_evaluation_episodes_do_not_adapt_the_noise(tmp_path):
    model = PEMADDPG(FixedOutcomeProbe(success=True), seed=0, **{**FAST, "learning_starts": 10})
    eval_env = make_stacked_vec_env(lambda: FixedOutcomeProbe(success=True))
    callback = EvalCallback(eval_env, eval_freq=10, n_eval_episodes=20, log_path=str(tmp_path), verbose=0)
    model.learn(20, callback=callback)  # 4 training episodes, 40 evaluation episodes
    # The first training episode ends at step 5, inside the random warm-up (learning_starts=10): not counted.
    assert model.exploration_noise.sigma == pytest.approx(0.2 - 3 * 0.02)
    assert (tmp_path / "evaluations.npz").exists()


def test_env_without_is_success_warns_once_and_keeps_sigma():
    model = PEMADDPG(FixedOutcomeProbe(report_success=False), seed=0, **{**FAST, "learning_starts": 10})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.learn(30)
    assert sum("is_success" in str(w.message) for w in caught) == 1
    assert model.exploration_noise.sigma == 0.2


def test_learn_without_budget_runs_the_episode_protocol_over_all_copies():
    env = make_stacked_vec_env(lambda: FixedOutcomeProbe(episode_length=5), n_envs=2, seed=0)
    model = PEMADDPG(env, n_episodes=7, seed=0, **{**FAST, "learning_starts": 10})
    model.learn()
    # 2 copies end an episode every 5 steps: the 7th (and 8th) episodes end at step 20 of each copy
    assert model.num_timesteps == 2 * 20
    assert model._total_timesteps == 8 * 5  # n_episodes x max_steps, rounded up to whole rounds of 2 copies


@pytest.mark.slow
def test_sb3_surface_callbacks_logger_progress_bar_evaluate(tmp_path):
    env = TargetActionProbe(n_agents=2, obs_dim=3)
    model = PEMADDPG(env, seed=0, **{**FAST, "learning_starts": 32})
    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    checkpoint = CheckpointCallback(save_freq=100, save_path=str(tmp_path / "ckpt"), save_replay_buffer=True)
    model.learn(200, callback=[checkpoint], log_interval=50, progress_bar=True)
    header = (tmp_path / "log" / "progress.csv").read_text().splitlines()[0].split(",")
    for key in (
        "train/critic_loss",
        "train/actor_loss",
        "train/noise_sigma",
        "train/per_weight_mean",
        "train/per_beta",
        "train/per_priority_max",
        "rollout/success_rate",
        "rollout/ep_rew_mean",
    ):
        assert key in header, key
    assert (tmp_path / "ckpt" / "rl_model_200_steps.zip").exists()
    assert (tmp_path / "ckpt" / "rl_model_replay_buffer_200_steps.pkl").exists()
    mean_reward, _ = evaluate_policy(model, model.get_env(), n_eval_episodes=5)
    assert np.isfinite(mean_reward)


def test_adapter_passes_check_env_and_forwards_infos():
    from stable_baselines3.common.env_checker import check_env

    from sb3_pemaddpg import ParallelEnvToGymEnv

    env = ParallelEnvToGymEnv(FixedOutcomeProbe(n_agents=3, episode_length=2))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env)
    obs, info = env.reset(seed=0)
    assert obs.shape == (3, 3) and info["state"].shape == (9,)
    _, _, terminated, truncated, info = env.step(env.action_space.sample())
    assert not terminated and not truncated and info["agent_rewards"].shape == (3,) and "is_success" not in info
    _, _, terminated, truncated, info = env.step(env.action_space.sample())
    assert terminated and not truncated and info["is_success"] is True
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 1)))


def test_bad_input_fails_early_and_clearly():
    class DiscreteProbe(TargetActionProbe):
        def action_space(self, agent):
            return spaces.Discrete(3)

    with pytest.raises(TypeError, match="Discrete|Box"):
        PEMADDPG(DiscreteProbe())
    with pytest.raises(TypeError, match="aec_to_parallel"):
        PEMADDPG(parallel_to_aec(TargetActionProbe()))

    class MismatchedProbe(TargetActionProbe):
        def observation_space(self, agent):
            return spaces.Box(-1, 1, (3 if agent == "agent_0" else 4,), np.float32)

        def _new_observations(self):
            return np.zeros((2, 4), np.float32)

        def _observations(self):
            return {a: self._obs[i, : self.observation_space(a).shape[0]] for i, a in enumerate(self.possible_agents)}

    with pytest.raises(ValueError, match="pad_spaces"):
        PEMADDPG(MismatchedProbe())
    padded = PEMADDPG(MismatchedProbe(), pad_spaces=True, **FAST)
    assert padded.observation_space.shape == (2, 4)
    with pytest.raises(ValueError, match="td_aggregation"):
        PEMADDPG(TargetActionProbe(), td_aggregation="median")
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        PEMADDPG(TargetActionProbe(), optimize_memory_usage=True)
    with pytest.raises(ValueError, match="stacked"):
        PEMADDPG(gym.make("Pendulum-v1"))
    with pytest.raises(ValueError, match="norm_reward"):
        PEMADDPG(VecNormalize(make_stacked_vec_env(TargetActionProbe)))
    with pytest.raises(ValueError, match="sigma"):
        PEMADDPG(TargetActionProbe(), noise_sigma=0.9)
    with pytest.raises(TypeError, match="unexpected keyword"):
        PEMADDPG(TargetActionProbe(), learning_rat=1e-3)


def test_observation_normalization_with_vec_normalize():
    env = VecNormalize(make_stacked_vec_env(lambda: TargetActionProbe(n_agents=2)), norm_reward=False)
    model = MADDPG(env, seed=0, **{**FAST, "learning_starts": 32}).learn(100)
    assert isinstance(model.replay_buffer, MultiAgentReplayBuffer)
    assert model.get_vec_normalize_env().obs_rms.count > 100


@pytest.mark.skipif(not th.cuda.is_available(), reason="no CUDA device on this machine")
def test_trains_on_cuda():
    model = PEMADDPG(TargetActionProbe(), seed=0, **{**FAST, "device": "cuda", "learning_starts": 32}).learn(100)
    assert next(model.policy.parameters()).is_cuda


def test_attention_critic_shared_heads_and_shared_actor_train():
    kwargs = {
        **FAST,
        "policy_kwargs": {**FAST["policy_kwargs"], "share_actor_parameters": True, "share_critic_heads": True},
    }
    model = PEMADDPG(TargetActionProbe(n_agents=3), seed=0, **kwargs).learn(300)
    assert model.actor.mu.n_members == 1 and model.critic.heads.n_members == 1


def test_dummy_vec_env_of_stacked_copies_is_accepted():
    env = DummyVecEnv([lambda: __import__("sb3_pemaddpg").ParallelEnvToGymEnv(TargetActionProbe())] * 2)
    model = PEMADDPG(env, **{**FAST, "learning_starts": 16}).learn(64)
    assert model.n_envs == 2 and model.agent_ids == ["agent_0", "agent_1"]


def test_subprocess_env_copies_train():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    env = make_stacked_vec_env(
        lambda: TargetActionProbe(n_agents=2),
        n_envs=2,
        seed=0,
        vec_env_cls=SubprocVecEnv,
        vec_env_kwargs={"start_method": "fork"},
    )
    try:
        model = PEMADDPG(env, seed=0, **{**FAST, "learning_starts": 16}).learn(100)
        assert model.num_timesteps == 100 and model.agent_ids == ["agent_0", "agent_1"]
    finally:
        env.close()


@pytest.mark.slow
def test_trains_on_the_urban_task_and_reports_its_outcomes():
    from urban_uav import urban_inspection_v0

    env = urban_inspection_v0.parallel_env(max_steps=60)
    model = PEMADDPG(env, seed=0, **{**FAST, "learning_starts": 64})
    model.learn(240)
    assert model.agent_ids == ["leader", "follower_0", "follower_1"]
    assert len(model.ep_success_buffer) >= 4  # every episode end reported is_success
    assert model.exploration_noise.sigma != 0.2  # and the noise adapted to it
    obs, _ = env.reset(seed=5)
    actions, _ = model.predict(obs, deterministic=True)
    assert set(actions) == set(env.possible_agents) and all(a.shape == (3,) for a in actions.values())
