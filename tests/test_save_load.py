"""Save and load, generic over every algorithm we ship (tests/conformance.py): the loaded model holds the same
parameters, acts the same and trains on; the replay buffer saves and loads."""

import numpy as np
import pytest
import torch as th
from conformance import NAMES, OFF_POLICY, build, make_env


def parameters(model):
    return {key: value.detach().clone() for key, value in model.policy.state_dict().items()}


def observations(model, n=6):
    space = model.observation_space
    space.seed(0)
    return np.stack([space.sample() for _ in range(n)])


@pytest.mark.parametrize("name", NAMES)
def test_a_saved_model_loads_with_its_parameters_acts_the_same_and_trains_on(name, tmp_path):
    model = build(name)
    model.learn(40)
    model.save(tmp_path / "model")
    loaded = type(model).load(tmp_path / "model", env=make_env(name), device="cpu")
    assert loaded.num_timesteps == model.num_timesteps >= 40  # MAPPO rounds up to whole rollouts
    expected = parameters(model)
    got = parameters(loaded)
    assert got.keys() == expected.keys()
    for key in expected:
        assert th.equal(got[key], expected[key]), key
    obs = observations(model)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    loaded.learn(16, reset_num_timesteps=False)
    assert loaded.num_timesteps >= model.num_timesteps + 16
    assert any(not th.equal(parameters(loaded)[key], expected[key]) for key in expected)  # it trained


@pytest.mark.parametrize("name", OFF_POLICY)
def test_the_replay_buffer_saves_and_loads(name, tmp_path):
    model = build(name)
    model.learn(30)
    model.save_replay_buffer(tmp_path / "replay")
    other = build(name, seed=1)
    other.load_replay_buffer(tmp_path / "replay")
    assert other.replay_buffer.size() == model.replay_buffer.size() > 0
    filled = model.replay_buffer.pos
    for field in ("observations", "actions", "rewards", "dones"):
        np.testing.assert_array_equal(
            getattr(other.replay_buffer, field)[:filled], getattr(model.replay_buffer, field)[:filled]
        )
