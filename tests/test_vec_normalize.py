"""VecNormalize, generic over every algorithm we ship (tests/conformance.py): a model trained under it, saved with
its statistics (SB3's VecNormalize.save) and loaded, acts the same on raw observations."""

import numpy as np
import pytest
from conformance import NAMES, build, make_env, off_policy
from stable_baselines3.common.vec_env import VecNormalize
from test_save_load import observations


@pytest.mark.parametrize("name", NAMES)
def test_a_model_trained_under_vec_normalize_acts_the_same_after_save_and_load(name, tmp_path):
    model = build(name, vec_normalize=True)
    normalizer = model.get_vec_normalize_env()
    normalizers = []
    if off_policy(model):  # the buffer stores raw observations: every training batch is normalized on sampling
        sample = model.replay_buffer.sample
        model.replay_buffer.sample = lambda batch_size, env=None: normalizers.append(env) or sample(batch_size, env)
    model.learn(40)
    assert normalizer is not None and normalizer.obs_rms.count > 40  # the statistics moved during training
    assert all(env is normalizer for env in normalizers) and (normalizers or not off_policy(model))
    model.save(tmp_path / "model")
    normalizer.save(tmp_path / "vecnormalize.pkl")

    env = VecNormalize.load(tmp_path / "vecnormalize.pkl", make_env(name))
    env.training = False
    loaded = type(model).load(tmp_path / "model", env=env, device="cpu")
    assert loaded.get_vec_normalize_env() is env
    np.testing.assert_array_equal(env.obs_rms.mean, normalizer.obs_rms.mean)
    raw = observations(model) * 3.0 + 1.0  # off the statistics' centre: normalization changes the actions
    expected, _ = model.predict(normalizer.normalize_obs(raw), deterministic=True)
    got, _ = loaded.predict(env.normalize_obs(raw), deterministic=True)
    np.testing.assert_array_equal(got, expected)
    unnormalized, _ = loaded.predict(raw, deterministic=True)
    assert not np.array_equal(unnormalized, got)  # the statistics matter here
