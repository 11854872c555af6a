"""sb3-pemaddpg: PE-MADDPG and MADDPG for Stable-Baselines3 on PettingZoo parallel envs.

The public names are imported on first use (PEP 562's module ``__getattr__``), so that importing a light
module of the package, such as the ONNX runtime :mod:`sb3_pemaddpg.deploy.onnx_policy` (numpy and onnxruntime
only), does not import torch and Stable-Baselines3. ``from sb3_pemaddpg import PEMADDPG`` works as before.

Layout (sb3-contrib's): one folder per algorithm (``pemaddpg/`` with MADDPG and the policies, ``mappo/``,
``ddpg/``), ``common/`` for what they share, ``deploy/`` for ONNX export. The module paths of 0.1
(``sb3_pemaddpg.buffers``, ``sb3_pemaddpg.policies``, ...) still import: see :mod:`sb3_pemaddpg._moved_modules`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from sb3_pemaddpg import _moved_modules

__version__ = "0.2.0"

_moved_modules.install()

#: Each public name -> the module that defines it.
_LAZY_NAMES: dict[str, str] = {
    "MADDPG": "sb3_pemaddpg.pemaddpg.pemaddpg",
    "PEMADDPG": "sb3_pemaddpg.pemaddpg.pemaddpg",
    "MAPPO": "sb3_pemaddpg.mappo.mappo",
    "make_ddpg_baseline": "sb3_pemaddpg.ddpg.ddpg",
    "StopTrainingOnTotalEpisodes": "sb3_pemaddpg.common.callbacks",
    "AdaptiveGaussianNoise": "sb3_pemaddpg.common.noise",
    "AttentionPolicy": "sb3_pemaddpg.pemaddpg.policies",
    "MlpPolicy": "sb3_pemaddpg.pemaddpg.policies",
    "MultiAgentPolicy": "sb3_pemaddpg.pemaddpg.policies",
    "MultiAgentReplayBuffer": "sb3_pemaddpg.common.buffers",
    "PrioritizedMultiAgentReplayBuffer": "sb3_pemaddpg.common.buffers",
    "SumTree": "sb3_pemaddpg.common.buffers",
    "ParallelEnvToGymEnv": "sb3_pemaddpg.common.env_adapter",
    "make_stacked_vec_env": "sb3_pemaddpg.common.env_adapter",
    "export_onnx": "sb3_pemaddpg.deploy.export",
    "OnnxPolicy": "sb3_pemaddpg.deploy.onnx_policy",
}

__all__ = [
    "MADDPG",
    "MAPPO",
    "PEMADDPG",
    "AdaptiveGaussianNoise",
    "AttentionPolicy",
    "MlpPolicy",
    "MultiAgentPolicy",
    "MultiAgentReplayBuffer",
    "OnnxPolicy",
    "ParallelEnvToGymEnv",
    "PrioritizedMultiAgentReplayBuffer",
    "StopTrainingOnTotalEpisodes",
    "SumTree",
    "export_onnx",
    "make_ddpg_baseline",
    "make_stacked_vec_env",
]


def __getattr__(name: str) -> Any:
    module = _LAZY_NAMES.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY_NAMES})


if TYPE_CHECKING:
    from sb3_pemaddpg.common.buffers import MultiAgentReplayBuffer, PrioritizedMultiAgentReplayBuffer, SumTree
    from sb3_pemaddpg.common.callbacks import StopTrainingOnTotalEpisodes
    from sb3_pemaddpg.common.env_adapter import ParallelEnvToGymEnv, make_stacked_vec_env
    from sb3_pemaddpg.common.noise import AdaptiveGaussianNoise
    from sb3_pemaddpg.ddpg.ddpg import make_ddpg_baseline
    from sb3_pemaddpg.deploy.export import export_onnx
    from sb3_pemaddpg.deploy.onnx_policy import OnnxPolicy
    from sb3_pemaddpg.mappo.mappo import MAPPO
    from sb3_pemaddpg.pemaddpg.pemaddpg import MADDPG, PEMADDPG
    from sb3_pemaddpg.pemaddpg.policies import AttentionPolicy, MlpPolicy, MultiAgentPolicy
