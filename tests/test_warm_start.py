"""Warm starts (sb3_pemaddpg.common.warm_start): the anchor survives save and load, and VecNormalize is honoured."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.vec_env import VecNormalize
from test_learning_aids import planner_for
from test_pemaddpg import FAST

from sb3_pemaddpg import MADDPG, PEMADDPG
from sb3_pemaddpg.common.buffers import MultiAgentReplayBuffer
from sb3_pemaddpg.common.env_adapter import make_stacked_vec_env
from sb3_pemaddpg.common.probe_envs import TargetActionProbe
from sb3_pemaddpg.common.warm_start import demonstrations_path

SMALL = {**FAST, "buffer_size": 500, "batch_size": 16, "policy_kwargs": dict(net_arch=[16, 16], embed_dim=8, n_heads=2)}
WARM = dict(n_transitions=60, bc_steps=3, critic_warmup_steps=3, seed=1)


def count_draws(buffer):
    """Count the batches drawn from ``buffer`` (its ``sample`` wrapped)."""
    draws = []
    sample = buffer.sample
    buffer.sample = lambda *args, **kwargs: draws.append(1) or sample(*args, **kwargs)
    return draws


@pytest.mark.parametrize("algo", [PEMADDPG, MADDPG])
def test_a_warm_started_model_saved_loaded_and_trained_on_keeps_drawing_anchor_batches(tmp_path, algo):
    probe = TargetActionProbe(n_agents=2, obs_dim=3)
    model = algo(probe, seed=0, **SMALL).warm_start(planner_for(probe), anchor_decay_steps=1_000, **WARM)
    model.learn(5)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "replay")  # the demonstrations are saved beside it
    assert demonstrations_path(tmp_path / "replay.pkl") == tmp_path / "replay_demonstrations.pkl"
    assert (tmp_path / "replay_demonstrations.pkl").is_file()

    loaded = algo.load(tmp_path / "model", env=TargetActionProbe(n_agents=2, obs_dim=3))
    assert loaded.anchor_active and loaded.anchor_decay_steps == 1_000
    assert loaded._warm_start_updates == model._warm_start_updates
    with pytest.raises(ValueError, match="demonstration buffer is not loaded"):
        loaded.learn(5, reset_num_timesteps=False)  # never a silent drop to weight 0

    loaded.load_replay_buffer(tmp_path / "replay")
    np.testing.assert_array_equal(loaded.demonstration_buffer.actions, model.demonstration_buffer.actions)
    assert loaded._anchor_weight() == pytest.approx(model._anchor_weight())
    draws = count_draws(loaded.demonstration_buffer)
    loaded.learn(10, reset_num_timesteps=False)
    assert len(draws) == 10  # one anchor batch per actor update

    loaded.drop_anchor()
    draws.clear()
    loaded.learn(5, reset_num_timesteps=False)
    assert loaded._anchor_weight() == 0.0 and draws == []


def test_a_decayed_anchor_needs_no_demonstrations_after_load(tmp_path):
    probe = TargetActionProbe(n_agents=2, obs_dim=3)
    model = MADDPG(probe, seed=0, **SMALL).warm_start(planner_for(probe), anchor_decay_steps=2, **WARM)
    model.learn(5)
    model.save(tmp_path / "model")
    loaded = MADDPG.load(tmp_path / "model", env=TargetActionProbe(n_agents=2, obs_dim=3))
    loaded.learn(5, reset_num_timesteps=False)  # w = 0 already: the plain loss, no buffer needed
    assert loaded._anchor_weight() == 0.0


def test_a_queried_demonstrator_must_be_set_again_after_load(tmp_path):
    probe = TargetActionProbe(n_agents=2, obs_dim=3)
    planner = planner_for(probe)
    model = MADDPG(probe, seed=0, **SMALL).warm_start(planner, anchor_demonstrator=planner, **WARM)
    model.save(tmp_path / "model")
    loaded = MADDPG.load(tmp_path / "model", env=TargetActionProbe(n_agents=2, obs_dim=3))
    with pytest.raises(ValueError, match="anchor_demonstrator"):
        loaded.learn(5)
    loaded.anchor_demonstrator = planner
    loaded.learn(5)


def test_saving_the_replay_buffer_of_a_warm_started_model_to_a_file_object_is_refused(tmp_path):
    probe = TargetActionProbe(n_agents=2, obs_dim=3)
    model = MADDPG(probe, seed=0, **SMALL).warm_start(planner_for(probe), **WARM)
    with open(tmp_path / "replay.pkl", "wb") as file, pytest.raises(ValueError, match="save_demonstration_buffer"):
        model.save_replay_buffer(file)


class OffsetProbe(TargetActionProbe):
    """The TargetActionProbe with observations around 10 (raw and normalized values differ by far)."""

    def _new_observations(self):
        return super()._new_observations() + 10.0

    def targets(self, obs):
        return super().targets(obs - 10.0)


def offset_planner(env):
    seen = []

    def planner(obs):
        seen.append(np.array(obs))
        return np.stack([env.targets(o) for o in obs])

    return planner, seen


@pytest.mark.parametrize("query", [False, True])
def test_warm_start_under_vec_normalize_stores_raw_and_samples_normalized(query):
    probe = OffsetProbe(n_agents=2, obs_dim=3)
    env = VecNormalize(make_stacked_vec_env(lambda: probe), norm_obs=True, norm_reward=False)
    planner, seen = offset_planner(probe)
    model = MADDPG(env, seed=0, **SMALL)
    warm = {**WARM, "n_transitions": 200, "bc_steps": 300}
    normalizers = []  # every batch of demonstrations (cloning, critic warm-up) is sampled through VecNormalize
    record = MultiAgentReplayBuffer.sample
    MultiAgentReplayBuffer.sample = lambda self, n, env=None: normalizers.append(env) or record(self, n, env)
    try:
        model.warm_start(planner, anchor_demonstrator=planner if query else None, **warm)
    finally:
        MultiAgentReplayBuffer.sample = record
    assert len(normalizers) == 300 + WARM["critic_warmup_steps"] and all(e is env for e in normalizers)
    demo = model.demonstration_buffer
    # The demonstrator saw raw observations, and the buffer stores them with its own (in-bound) actions.
    assert np.concatenate(seen).mean() == pytest.approx(10.0, abs=0.2)
    assert demo.observations.mean() == pytest.approx(10.0, abs=0.2)
    assert demo.next_observations.mean() == pytest.approx(10.0, abs=0.2)
    targets = np.stack([probe.targets(o) for o in demo.observations[:, 0]])
    np.testing.assert_allclose(demo.actions[:, 0], targets[..., 0], atol=1e-5)
    # Sampled through the model's VecNormalize, once: the copied demonstrations and the anchor's batch.
    replay = model.replay_buffer.sample(128, env=model._vec_normalize_env)
    assert abs(replay.observations.mean().item()) < 0.3
    assert abs(model._sample_demonstrations(128).observations.mean().item()) < 0.3
    # The actors were cloned on normalized observations, as they will act on them.
    batch = model._sample_demonstrations(128)
    with th.no_grad():
        assert (model.actor(batch.observations) - batch.actions).abs().mean() < 0.1
    seen.clear()
    model.learn(10)
    if query:  # the queried demonstrator reads the replay batch unnormalized
        assert np.concatenate(seen).mean() == pytest.approx(10.0, abs=0.3)


def test_the_warm_start_syncs_the_target_actors_warms_the_critics_softly_and_records_its_update_count():
    probe = TargetActionProbe(n_agents=2, obs_dim=3)
    model = MADDPG(probe, seed=0, **{**SMALL, "learning_starts": 20})
    model.learn(40)  # updates before the warm start: the anchor's decay counts from the warm start
    updates = model._n_updates
    assert updates > 0
    critic_target = [p.detach().clone() for p in model.critic_target.parameters()]
    model.warm_start(planner_for(probe), anchor_decay_steps=10, **WARM)
    assert model._warm_start_updates == updates and model._anchor_weight() == 1.0
    # Behaviour cloning moved the actors; their targets follow them exactly.
    for actor, target in zip(model.actor.parameters(), model.actor_target.parameters()):
        assert th.equal(actor, target)
    # The critics' targets moved softly (tau < 1): off where they were, and off the critics.
    moved = [p.detach() for p in model.critic_target.parameters()]
    assert any(not th.equal(before, after) for before, after in zip(critic_target, moved))
    assert any(not th.equal(c, t) for c, t in zip(model.critic.parameters(), model.critic_target.parameters()))


def test_warm_start_settings_are_checked_at_their_bounds():
    probe = TargetActionProbe(n_agents=2, obs_dim=3)
    planner = planner_for(probe)
    model = MADDPG(probe, seed=0, **SMALL)
    for bad, match in (
        (dict(bc_steps=-1), "bc_steps must be >= 0"),
        (dict(critic_warmup_steps=-1), "critic_warmup_steps must be >= 0"),
        (dict(anchor_alpha=0.0), "anchor_alpha must be > 0"),
        (dict(anchor_decay_steps=0), "anchor_decay_steps must be >= 1"),
        (dict(anchor_demonstrator=42), "anchor_demonstrator must be callable"),
    ):
        with pytest.raises((ValueError, TypeError), match=match):
            model.warm_start(planner, **{**WARM, **bad})
    # The bounds themselves are allowed: no cloning, no warm-up, an anchor that decays in one update.
    model.warm_start(planner, **{**WARM, "bc_steps": 0, "critic_warmup_steps": 0, "anchor_decay_steps": 1})
    assert model.anchor_decay_steps == 1 and model._last_obs is None  # `learn` resets the env the recording moved


def test_the_recording_is_seeded_and_perturbed_as_asked_and_cloning_uses_its_learning_rate():
    probe = TargetActionProbe(n_agents=2, obs_dim=3)
    planner = planner_for(probe)

    def warm(**kwargs):
        return MADDPG(probe, seed=0, **SMALL).warm_start(planner, **{**WARM, **kwargs})

    first, again, other = warm(), warm(), warm(seed=2)
    np.testing.assert_array_equal(first.demonstration_buffer.observations, again.demonstration_buffer.observations)
    assert not np.array_equal(first.demonstration_buffer.observations, other.demonstration_buffer.observations)
    noisy = warm(demonstration_noise=0.3)
    np.testing.assert_array_equal(
        noisy.demonstration_buffer.observations[0], first.demonstration_buffer.observations[0]
    )
    assert not np.allclose(noisy.demonstration_buffer.actions, first.demonstration_buffer.actions)
    frozen = MADDPG(probe, seed=0, **SMALL)
    before = [p.detach().clone() for p in frozen.actor.parameters()]
    frozen.warm_start(planner, **{**WARM, "bc_learning_rate": 0.0, "bc_steps": 5})
    assert all(th.equal(b, a) for b, a in zip(before, frozen.actor.parameters()))  # lr 0: the actors stay
