"""Models and a replay buffer saved by the flat layout of 0.1 (commit 9757e65) still load.

SB3's zips and buffer pickles name classes by module path (``sb3_pemaddpg.pemaddpg.policies.AttentionPolicy``,
``sb3_pemaddpg.common.buffers.PrioritizedMultiAgentReplayBuffer``, ``sb3_pemaddpg.common.noise.AdaptiveGaussianNoise``,
``sb3_pemaddpg.mappo.MAPPOPolicy``); the package keeps those paths as re-exports of the moved modules.
The fixture and the script that made it: ``tests/fixtures/saved_before_layout/``.
"""

import importlib
from pathlib import Path

import numpy as np
import pytest

from sb3_pemaddpg import MADDPG, PEMADDPG, AdaptiveGaussianNoise, PrioritizedMultiAgentReplayBuffer
from sb3_pemaddpg._moved_modules import MOVED_MODULES
from sb3_pemaddpg.common.agents_as_envs import make_agents_vec_env
from sb3_pemaddpg.common.probe_envs import TargetActionProbe, TargetProbeEnv
from sb3_pemaddpg.mappo import MAPPO, MAPPOPolicy
from sb3_pemaddpg.pemaddpg.policies import AttentionPolicy, MlpPolicy

FIXTURE = Path(__file__).parent / "fixtures" / "saved_before_layout"


def assert_same_actions(actual, recorded):
    # The weights load exactly; the forward pass is float32 on this CPU's kernels (AVX2 or AVX-512 GEMM),
    # which may round the last bit differently from the recording machine's: a wrong load is off by far more.
    np.testing.assert_allclose(actual, recorded, rtol=1e-5, atol=1e-7)


@pytest.fixture(scope="module")
def expected():
    return dict(np.load(FIXTURE / "expected.npz"))


def test_pemaddpg_model_and_prioritized_buffer_reload(expected):
    model = PEMADDPG.load(FIXTURE / "pemaddpg.zip", env=TargetActionProbe(n_agents=2, obs_dim=3), device="cpu")
    assert isinstance(model.policy, AttentionPolicy) and model.policy.n_critics == 2
    assert_same_actions(model.predict(expected["obs"], deterministic=True)[0], expected["pemaddpg_actions"])
    assert isinstance(model.exploration_noise, AdaptiveGaussianNoise)
    assert model.exploration_noise.sigma == expected["pemaddpg_sigma"]
    model.load_replay_buffer(FIXTURE / "pemaddpg_replay_buffer.pkl")
    buffer = model.replay_buffer
    assert isinstance(buffer, PrioritizedMultiAgentReplayBuffer)
    assert buffer.pos == expected["buffer_pos"]
    np.testing.assert_array_equal(buffer.observations[: buffer.pos], expected["buffer_observations"])
    np.testing.assert_array_equal(buffer.tree.tree, expected["buffer_tree"])
    assert buffer.max_priority == expected["buffer_max_priority"]
    model.learn(40, reset_num_timesteps=False)  # and trains on
    assert model.num_timesteps == 240


def test_maddpg_model_reloads(expected):
    model = MADDPG.load(FIXTURE / "maddpg.zip", device="cpu")
    assert isinstance(model.policy, MlpPolicy)
    assert_same_actions(model.predict(expected["obs"], deterministic=True)[0], expected["maddpg_actions"])


def test_mappo_model_reloads(expected):
    env = make_agents_vec_env(lambda: TargetProbeEnv(), agent_id=True, global_state=True, seed=0)
    model = MAPPO.load(FIXTURE / "mappo.zip", env=env, device="cpu")
    assert isinstance(model.policy, MAPPOPolicy)
    actions = model.predict(expected["mappo_obs"], deterministic=True)[0]
    assert_same_actions(actions, expected["mappo_actions"])


@pytest.mark.parametrize("old_path", sorted(MOVED_MODULES))
def test_every_old_module_path_gives_the_objects_of_its_new_home(old_path):
    old = importlib.import_module(old_path)
    for home in MOVED_MODULES[old_path]:
        new = importlib.import_module(home)
        public = [name for name in vars(new) if not name.startswith("_")]
        assert public and all(getattr(old, name) is getattr(new, name) for name in public)
