"""Resume from a checkpoint: it continues the run exactly, and never replays the first segment's episodes."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from sb3_pemaddpg import MADDPG, PEMADDPG
from sb3_pemaddpg.common.checkpoints import (
    RANDOM_STATE_FILE,
    ResumableCheckpointCallback,
    list_checkpoints,
    load_checkpoint,
)
from sb3_pemaddpg.common.env_adapter import make_stacked_vec_env
from sb3_pemaddpg.common.probe_envs import TargetActionProbe

TOTAL, EVERY = 300, 100
#: Noise of every kind drawn: the random warm-up, PER, the adaptive noise, twin critics' target smoothing.
CONFIGS = {
    "PEMADDPG": (PEMADDPG, {}),
    "MADDPG-twin": (MADDPG, dict(policy_kwargs=dict(net_arch=[16, 16]), twin_critics=True)),
}


def make_env():
    # Episodes of 7 steps on 2 copies: every checkpoint falls inside episodes, which the resume must continue.
    return make_stacked_vec_env(lambda: TargetActionProbe(n_agents=2, obs_dim=3, episode_length=7), n_envs=2, seed=3)


def make_model(name: str):
    cls, extra = CONFIGS[name]
    kwargs = dict(learning_starts=40, batch_size=16, buffer_size=1000, policy_kwargs=dict(net_arch=[16, 16]))
    kwargs.update(extra)
    return cls(make_env(), seed=0, device="cpu", **kwargs)


def parameters(model) -> dict[str, th.Tensor]:
    return {name: value.detach().clone() for name, value in model.policy.state_dict().items()}


class RecordObservations(BaseCallback):
    def __init__(self) -> None:
        super().__init__()
        self.observations: list[np.ndarray] = []

    def _on_step(self) -> bool:
        self.observations.append(self.locals["new_obs"].copy())
        return True


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_a_resumed_run_ends_with_the_parameters_of_the_uninterrupted_run(name, tmp_path):
    model = make_model(name)
    model.learn(TOTAL, callback=ResumableCheckpointCallback(EVERY, tmp_path, keep=10))
    assert [p.name for p in list_checkpoints(tmp_path)] == ["checkpoint_100", "checkpoint_200", "checkpoint_300"]
    expected = parameters(model)

    for steps in (100, 200):
        resumed, steps_left = load_checkpoint(type(model), tmp_path / f"checkpoint_{steps}", make_env(), device="cpu")
        assert resumed.num_timesteps == steps and steps_left == TOTAL - steps
        resumed.learn(steps_left, reset_num_timesteps=False)
        got = parameters(resumed)
        assert got.keys() == expected.keys()
        for key in expected:
            assert th.equal(got[key], expected[key]), f"resumed at {steps}: {key} differs"
        np.testing.assert_array_equal(resumed.replay_buffer.observations, model.replay_buffer.observations)
        np.testing.assert_array_equal(resumed.replay_buffer.actions, model.replay_buffer.actions)
        assert resumed._episode_num == model._episode_num
        if resumed.exploration_noise is not None:
            assert resumed.exploration_noise.sigma == model.exploration_noise.sigma


def test_the_checkpoint_of_step_n_holds_step_n(tmp_path):
    model = make_model("PEMADDPG")
    model.learn(TOTAL, callback=ResumableCheckpointCallback(EVERY, tmp_path, keep=10))
    loaded, _ = load_checkpoint(PEMADDPG, tmp_path / "checkpoint_100", make_env(), device="cpu")
    # 2 copies: 50 rows of 2 transitions each; the last one (steps 99 and 100) is stored.
    assert loaded.replay_buffer.pos == 50
    np.testing.assert_array_equal(loaded.replay_buffer.observations[:50], model.replay_buffer.observations[:50])


@pytest.mark.slow
def test_a_resume_without_the_random_streams_does_not_replay_the_first_episodes(tmp_path):
    first = RecordObservations()
    model = make_model("PEMADDPG")
    model.learn(TOTAL, callback=CallbackList([first, ResumableCheckpointCallback(EVERY, tmp_path, keep=10)]))
    # As a Ctrl-C's checkpoint, or a SubprocVecEnv's: the resume starts from a reset with a derived seed.
    (tmp_path / "checkpoint_100" / RANDOM_STATE_FILE).unlink()
    resumed, steps_left = load_checkpoint(PEMADDPG, tmp_path / "checkpoint_100", make_env(), device="cpu")
    after = RecordObservations()
    resumed.learn(50, reset_num_timesteps=False, callback=after)  # 25 steps of the 2 copies
    original, resumed_steps = np.stack(first.observations[:25]), np.stack(after.observations)
    assert original.shape == resumed_steps.shape == (25, 2, 2, 3)
    replayed = np.isclose(original, resumed_steps).all(axis=(2, 3))
    assert not replayed.any(), "the resumed run replays the first run's observations"
