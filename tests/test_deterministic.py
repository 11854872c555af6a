"""Determinism, generic over every algorithm we ship (tests/conformance.py): one seed, one training, one set of
parameters; deterministic predictions repeat."""

import numpy as np
import pytest
import torch as th
from conformance import NAMES, build
from test_save_load import observations, parameters


@pytest.mark.parametrize("name", NAMES)
def test_two_trainings_with_one_seed_learn_the_same_parameters(name):
    # One after the other, as a user runs them: SB3 seeds the global generators when a model is built.
    first = build(name, seed=5).learn(40)
    second = build(name, seed=5).learn(40)
    expected, got = parameters(first), parameters(second)
    for key in expected:
        assert th.equal(got[key], expected[key]), key
    other = build(name, seed=6).learn(40)
    assert any(not th.equal(parameters(other)[key], expected[key]) for key in expected)  # the seed matters


@pytest.mark.parametrize("name", NAMES)
def test_deterministic_predictions_repeat(name):
    model = build(name)
    model.learn(30)
    obs = observations(model)
    actions = [model.predict(obs, deterministic=True)[0] for _ in range(3)]
    np.testing.assert_array_equal(actions[0], actions[1])
    np.testing.assert_array_equal(actions[0], actions[2])
    assert actions[0].shape == (len(obs), *model.action_space.shape)
