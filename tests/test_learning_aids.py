"""What long trainings need: the saturation penalty, warm starts from a demonstrator, checkpoints and resume,
denormal flushing and the episode budget."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from test_pemaddpg import FAST

from sb3_pemaddpg import MADDPG, PEMADDPG
from sb3_pemaddpg.common.checkpoints import ResumableCheckpointCallback, list_checkpoints, load_checkpoint
from sb3_pemaddpg.common.demonstrations import collect_demonstrations
from sb3_pemaddpg.common.env_adapter import make_stacked_vec_env
from sb3_pemaddpg.common.probe_envs import ConstantTargetProbe, FixedOutcomeProbe, TargetActionProbe


def saturate(model, pre_activation=-10.0):
    """Make every actor output ``tanh(pre_activation)`` whatever it observes, targets included."""
    last = model.actor.mu[-2]
    with th.no_grad():
        last.weight.zero_()
        last.bias.fill_(pre_activation)
    model.actor_target.load_state_dict(model.actor.state_dict())


@pytest.mark.slow
@pytest.mark.parametrize("penalty", [1e-3, 0.0])
def test_a_saturated_actor_comes_back_from_the_bound_only_with_the_penalty(penalty):
    env = ConstantTargetProbe(target=0.5, n_agents=2, obs_dim=3)
    model = MADDPG(env, seed=0, actor_preactivation_penalty=penalty, **FAST)
    saturate(model)
    model.learn(3000)
    obs = th.as_tensor(np.random.default_rng(0).uniform(-1, 1, (256, 2, 3)), dtype=th.float32)
    with th.no_grad():
        actions = model.actor(obs).numpy()
    if penalty > 0:
        assert np.abs(actions - 0.5).mean() < 0.1, actions.mean()
    else:  # tanh' ~ 1e-8 at -10: the policy gradient alone cannot move it
        assert actions.max() < -0.999


def test_denormals_are_flushed_inside_learn_only():
    seen = []

    class Probe(BaseCallback):
        def _on_step(self) -> bool:
            seen.append((th.tensor([1e-39]) * 0.5).item())
            return False

    model = MADDPG(TargetActionProbe(n_agents=2, obs_dim=3), seed=0, **FAST)
    model.learn(10, callback=Probe())
    assert seen == [0.0]
    assert (th.tensor([1e-39]) * 0.5).item() > 0  # reset at the end of learn()
    MADDPG(TargetActionProbe(n_agents=2, obs_dim=3), seed=0, flush_denormal=False, **FAST).learn(10, callback=Probe())
    assert seen[-1] > 0


@pytest.mark.parametrize("algo", [MADDPG, PEMADDPG])
def test_training_leaves_the_target_networks_plain_leaves(algo):
    # Targets that record autograd history (an in-place update in grad mode) grow memory every update.
    twin = {**FAST, "twin_critics": True}
    model = algo(TargetActionProbe(n_agents=2, obs_dim=3), seed=0, **twin)
    before = [p.clone() for p in model.policy.critic_target_parameters()]
    model.learn(FAST["learning_starts"] + 20)
    targets = list(model.actor_target.parameters()) + model.policy.critic_target_parameters()
    assert all(p.grad_fn is None and not p.requires_grad for p in targets)
    assert any(not th.equal(old, new) for old, new in zip(before, model.policy.critic_target_parameters()))


def test_the_episode_budget_holds_with_a_plain_callable_and_on_resume():
    calls = []
    model = MADDPG(FixedOutcomeProbe(success=False), seed=0, n_episodes=6, **{**FAST, "learning_starts": 10})
    model.learn(callback=lambda locals_, globals_: calls.append(1) or True)
    assert model._episode_num == 6 and model.num_timesteps == 30 and calls
    model.n_episodes = 10
    model.learn(reset_num_timesteps=False)
    assert model._episode_num == 10 and model.num_timesteps == 50
    with pytest.raises(ValueError, match="already spent"):
        model.learn(reset_num_timesteps=False)


class Snapshot(BaseCallback):
    """The training state at one step, as an uninterrupted run has it."""

    def __init__(self, at: int):
        super().__init__()
        self.at, self.state = at, None

    def _on_step(self) -> bool:
        if self.num_timesteps == self.at:
            model = self.model
            self.state = dict(
                num_timesteps=model.num_timesteps,
                episodes=model._episode_num,
                sigma=model.exploration_noise.sigma,
                progress=model._current_progress_remaining,
                lr=model.actor.optimizer.param_groups[0]["lr"],
                beta=model.replay_buffer.beta,
                observations=model.replay_buffer.observations.copy(),
                tree=model.replay_buffer.tree.tree.copy(),
                max_priority=model.replay_buffer.max_priority,
            )
        return True


@pytest.mark.slow
def test_a_checkpoint_resumes_where_the_run_stood(tmp_path):
    # One update per 10 steps keeps 2 x 4000 steps cheap; the schedules still advance every step.
    kwargs = {**FAST, "seed": 0, "learning_rate": lambda progress: 1e-3 * progress, "train_freq": 10}
    make_env = lambda: FixedOutcomeProbe(success=False, n_agents=2, obs_dim=3)  # noqa: E731
    model = PEMADDPG(make_env(), **kwargs)
    snapshot = Snapshot(at=2000)
    checkpoints = ResumableCheckpointCallback(save_freq=1000, save_path=tmp_path, keep=2)
    model.learn(4000, callback=CallbackList([snapshot, checkpoints]))
    assert [p.name for p in list_checkpoints(tmp_path)] == ["checkpoint_3000", "checkpoint_4000"]

    # A run stopped at 2000 steps: its checkpoints stop there too.
    stopped = PEMADDPG(make_env(), **kwargs)
    stopped.learn(4000, callback=CallbackList([StopAt(2000), ResumableCheckpointCallback(1000, tmp_path / "stopped")]))
    resumed, steps_left = load_checkpoint(PEMADDPG, tmp_path / "stopped", env=make_env(), device="cpu")
    state = snapshot.state
    assert steps_left == 2000 and resumed.num_timesteps == state["num_timesteps"] == 2000
    assert resumed._episode_num == state["episodes"]
    assert resumed.exploration_noise.sigma == pytest.approx(state["sigma"])
    assert resumed.replay_buffer.beta == pytest.approx(state["beta"])
    assert resumed.actor.optimizer.param_groups[0]["lr"] == pytest.approx(state["lr"])
    np.testing.assert_array_equal(resumed.replay_buffer.observations, state["observations"])
    np.testing.assert_array_equal(resumed.replay_buffer.tree.tree, state["tree"])
    assert resumed.replay_buffer.max_priority == state["max_priority"]
    resumed.learn(steps_left, reset_num_timesteps=False)
    assert resumed.num_timesteps == model.num_timesteps == 4000
    # The interrupted episode restarts from a reset: at most one episode fewer.
    assert model._episode_num - 1 <= resumed._episode_num <= model._episode_num
    assert resumed.exploration_noise.sigma == pytest.approx(model.exploration_noise.sigma)
    assert resumed.actor.optimizer.param_groups[0]["lr"] == pytest.approx(model.actor.optimizer.param_groups[0]["lr"])
    assert resumed.replay_buffer.beta == pytest.approx(model.replay_buffer.beta)


class StopAt(BaseCallback):
    def __init__(self, at: int):
        super().__init__()
        self.at = at

    def _on_step(self) -> bool:
        return self.num_timesteps < self.at


def planner_for(env):
    """A perfect demonstrator of the TargetActionProbe (its known optimum)."""
    return lambda obs: np.stack([env.targets(o) for o in obs])


@pytest.mark.slow
@pytest.mark.parametrize("algo", [PEMADDPG, MADDPG])
def test_a_warm_start_clones_the_demonstrator_and_keeps_its_transitions(algo):
    probe = TargetActionProbe(n_agents=2, obs_dim=3)
    model = algo(probe, seed=0, **{**FAST, "buffer_size": 600})
    model.warm_start(
        planner_for(probe), n_transitions=500, bc_steps=600, critic_warmup_steps=300, anchor_decay_steps=400, seed=1
    )
    demo = model.demonstration_buffer
    assert demo.full and demo.buffer_size == 500 and model.replay_buffer.pos == 500
    # The stored demonstrations are the demonstrator's actions, scaled to [-1, 1] (here the identity).
    targets = np.stack([probe.targets(o) for o in demo.observations[:, 0]])
    np.testing.assert_allclose(demo.actions[:, 0], targets.reshape(500, -1), atol=1e-6)
    obs = th.as_tensor(np.random.default_rng(2).uniform(-1, 1, (256, 2, 3)), dtype=th.float32)
    best = np.stack([probe.targets(o) for o in obs.numpy()])
    with th.no_grad():
        assert np.abs(model.actor(obs).numpy() - best).mean() < 0.05  # cloned
        q = model.critic(obs, th.as_tensor(best, dtype=th.float32)).numpy()
    assert np.abs(q).mean() < 0.1  # warmed up: the demonstrator's reward here is ~0
    kept = demo.observations.copy()
    model.learn(600)
    np.testing.assert_array_equal(model.demonstration_buffer.observations, kept)  # never overwritten
    assert model._anchor_weight() == 0.0  # decayed over 400 updates
    with th.no_grad():
        assert np.abs(model.actor(obs).numpy() - best).mean() < 0.1  # still good after learning on


def test_a_warm_start_from_a_dataset_or_without_the_replay_copy():
    probe = TargetActionProbe(n_agents=2, obs_dim=3)
    recorded = collect_demonstrations(make_stacked_vec_env(lambda: probe), planner_for(probe), 100, seed=0)
    dataset = dict(
        observations=recorded.observations[:, 0],
        actions=recorded.actions[:, 0].reshape(100, 2, 1),
        rewards=recorded.rewards[:, 0],
        next_observations=recorded.next_observations[:, 0],
        dones=recorded.dones[:, 0],
    )
    model = MADDPG(probe, seed=0, **FAST).warm_start(dataset, bc_steps=1, critic_warmup_steps=1, copy_to_replay=False)
    np.testing.assert_array_equal(model.demonstration_buffer.actions, recorded.actions)
    assert model.replay_buffer.pos == 0 and model.learning_starts == 0
    with pytest.raises(ValueError, match="lacks"):
        model.warm_start({"observations": dataset["observations"]})
    with pytest.raises(ValueError, match="shape"):
        model.warm_start(lambda obs: np.zeros((1, 2, 5)), n_transitions=10)


def test_noisy_demonstrations_store_the_executed_actions():
    probe = TargetActionProbe(n_agents=2, obs_dim=3)
    vec = make_stacked_vec_env(lambda: probe)
    recorded = collect_demonstrations(vec, planner_for(probe), 2000, seed=0, noise_std=0.1)
    stored = recorded.actions[:, 0].reshape(2000, 2)  # (T, n_agents); the probe's actions are [-1, 1] already
    wanted = np.stack([probe.targets(o)[:, 0] for o in recorded.observations[:, 0]])
    assert np.std(stored - wanted) == pytest.approx(0.1, rel=0.1)
    # The env executed the stored (noisy) action: the probe's reward is -(a - t)^2 per agent.
    np.testing.assert_allclose(recorded.rewards[:, 0], -((stored - wanted) ** 2), atol=1e-5)
    again = collect_demonstrations(vec, planner_for(probe), 2000, seed=0, noise_std=0.1)
    np.testing.assert_array_equal(again.actions, recorded.actions)  # seeded: reproducible
    plain = collect_demonstrations(vec, planner_for(probe), 50, seed=0)
    planned = [probe.targets(o)[:, 0] for o in plain.observations[:, 0]]
    np.testing.assert_allclose(plain.actions[:, 0].reshape(50, 2), planned, atol=1e-6)
    with pytest.raises(ValueError, match="noise_std"):
        collect_demonstrations(vec, planner_for(probe), 10, noise_std=-0.1)
    with pytest.raises(ValueError, match="already recorded"):
        MADDPG(probe, seed=0, **FAST).warm_start(plain, demonstration_noise=0.1)


def test_demonstrations_fill_whole_rows_of_a_multi_env_replay_buffer():
    probe = TargetActionProbe(n_agents=2, obs_dim=3)
    recorded = collect_demonstrations(make_stacked_vec_env(lambda: probe), planner_for(probe), 5, seed=0)
    model = MADDPG(make_stacked_vec_env(lambda: TargetActionProbe(n_agents=2, obs_dim=3), n_envs=2), seed=0, **FAST)
    model.warm_start(recorded, bc_steps=1, critic_warmup_steps=1)
    replay = model.replay_buffer
    assert replay.pos == 3  # 5 transitions in rows of 2, the last row completed with the first again
    stored = replay.observations[:3].reshape(6, 2, 3)
    np.testing.assert_array_equal(stored[:5], recorded.observations[:5, 0])
    np.testing.assert_array_equal(stored[5], recorded.observations[0, 0])
    np.testing.assert_array_equal(replay.rewards[:3].reshape(6, 2)[:5], recorded.rewards[:5, 0])
