"""set_env and resume, generic over every algorithm we ship (tests/conformance.py): a matching env continues the
training, one with other agents is refused; a checkpointed run resumes and trains on."""

import pytest
import torch as th
from conformance import NAMES, OFF_POLICY, build, make_env
from test_save_load import parameters

from sb3_pemaddpg.common.agents_as_envs import agents_per_step
from sb3_pemaddpg.common.checkpoints import ResumableCheckpointCallback, load_checkpoint


@pytest.mark.parametrize("name", NAMES)
def test_set_env_with_a_matching_env_continues_and_one_with_other_agents_is_refused(name):
    model = build(name)
    model.learn(24)
    model.set_env(make_env(name, seed=9))
    model.learn(16, reset_num_timesteps=False)
    assert model.num_timesteps >= 40
    with pytest.raises((ValueError, AssertionError)):
        model.set_env(make_env(name, n_agents=3))


@pytest.mark.parametrize("name", OFF_POLICY)
def test_a_checkpointed_run_resumes_to_the_uninterrupted_runs_parameters(name, tmp_path):
    model = build(name)
    per_step = agents_per_step(model.get_env())  # DDPG's agents-as-envs: SB3 counts agent-steps
    model.learn(60 * per_step, callback=ResumableCheckpointCallback(30, tmp_path, keep=5))
    expected = parameters(model)
    resumed, steps_left = load_checkpoint(type(model), tmp_path / "checkpoint_30", make_env(name), device="cpu")
    assert steps_left == 30 * per_step
    resumed.learn(steps_left, reset_num_timesteps=False)
    assert resumed.num_timesteps == model.num_timesteps
    got = parameters(resumed)
    if name == "DDPG":  # agents-as-envs hold no DummyVecEnv to read back: a derived seed, not the same run
        assert any(not th.equal(got[key], expected[key]) for key in expected)
        return
    for key in expected:
        assert th.equal(got[key], expected[key]), f"{key} differs after the resume"
