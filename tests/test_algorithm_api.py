"""The algorithms' constructor as SB3 writes it: explicit signatures, one twin-critics setting, clear errors for
contradicting replay settings, TensorBoard runs named after the algorithm."""

import inspect

import pytest
from test_pemaddpg import FAST

from sb3_pemaddpg import MADDPG, PEMADDPG
from sb3_pemaddpg.common.buffers import MultiAgentReplayBuffer, PrioritizedMultiAgentReplayBuffer
from sb3_pemaddpg.common.probe_envs import TargetActionProbe


def probe():
    return TargetActionProbe(n_agents=2, obs_dim=3)


def test_maddpg_lists_pemaddpgs_parameters_with_its_modules_off():
    maddpg, pemaddpg = inspect.signature(MADDPG).parameters, inspect.signature(PEMADDPG).parameters
    assert list(maddpg) == list(pemaddpg) and "kwargs" not in maddpg
    differ = {name for name in pemaddpg if maddpg[name].default != pemaddpg[name].default}
    assert differ == {"prioritized_replay", "adaptive_noise"}
    assert maddpg["prioritized_replay"].default is False and maddpg["adaptive_noise"].default is False
    model = MADDPG(probe(), **FAST)
    assert not model.prioritized_replay and not model.exploration_noise.adaptive
    assert type(model.replay_buffer) is MultiAgentReplayBuffer and model.policy_class.__name__ == "MlpPolicy"


@pytest.mark.parametrize("algo", [MADDPG, PEMADDPG])
def test_tensorboard_runs_are_named_after_the_algorithm(tmp_path, algo):
    algo(probe(), tensorboard_log=str(tmp_path), **{**FAST, "learning_starts": 1}).learn(2)
    assert [path.name for path in tmp_path.iterdir()] == [f"{algo.__name__}_1"]


def test_replay_settings_that_contradict_each_other_are_refused():
    with pytest.raises(ValueError, match="contradicts per_alpha=0.6"):
        PEMADDPG(probe(), replay_buffer_kwargs=dict(alpha=0.9), **FAST)
    with pytest.raises(ValueError, match="contradicts td_aggregation='max'"):
        PEMADDPG(probe(), td_aggregation="max", replay_buffer_kwargs=dict(td_aggregation="sum"), **FAST)
    with pytest.raises(ValueError, match="prioritized_replay=True contradicts replay_buffer_class"):
        PEMADDPG(probe(), replay_buffer_class=MultiAgentReplayBuffer, **FAST)
    with pytest.raises(ValueError, match="prioritized_replay=False contradicts"):
        MADDPG(probe(), replay_buffer_class=PrioritizedMultiAgentReplayBuffer, **FAST)
    with pytest.raises(ValueError, match="uniform"):
        MADDPG(probe(), replay_buffer_kwargs=dict(beta=0.5), **FAST)
    # The same value twice says nothing contradictory; it is used.
    model = PEMADDPG(probe(), per_alpha=0.7, replay_buffer_kwargs=dict(alpha=0.7), **FAST)
    assert model.replay_buffer.alpha == 0.7
