"""sb3-pemaddpg: PE-MADDPG and MADDPG for Stable-Baselines3 on PettingZoo parallel envs.

The public names are imported on first use (PEP 562's module ``__getattr__``), so that importing a light
module of the package, such as the ONNX runtime :mod:`sb3_pemaddpg.onnx_policy` (numpy and onnxruntime
only), does not import torch and Stable-Baselines3. ``from sb3_pemaddpg import PEMADDPG`` works as before.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: Each public name -> the module that defines it.
_LAZY_NAMES: dict[str, str] = {
    "MADDPG": "sb3_pemaddpg.pemaddpg",
    "PEMADDPG": "sb3_pemaddpg.pemaddpg",
    "StopTrainingOnTotalEpisodes": "sb3_pemaddpg.pemaddpg",
    "AdaptiveGaussianNoise": "sb3_pemaddpg.noise",
    "AttentionPolicy": "sb3_pemaddpg.policies",
    "MlpPolicy": "sb3_pemaddpg.policies",
    "MultiAgentPolicy": "sb3_pemaddpg.policies",
    "MultiAgentReplayBuffer": "sb3_pemaddpg.buffers",
    "PrioritizedMultiAgentReplayBuffer": "sb3_pemaddpg.buffers",
    "SumTree": "sb3_pemaddpg.buffers",
    "ParallelEnvToGymEnv": "sb3_pemaddpg.env_adapter",
    "make_stacked_vec_env": "sb3_pemaddpg.env_adapter",
    "export_onnx": "sb3_pemaddpg.export",
    "OnnxPolicy": "sb3_pemaddpg.onnx_policy",
}

__all__ = [
    "MADDPG",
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
    from sb3_pemaddpg.buffers import MultiAgentReplayBuffer, PrioritizedMultiAgentReplayBuffer, SumTree
    from sb3_pemaddpg.env_adapter import ParallelEnvToGymEnv, make_stacked_vec_env
    from sb3_pemaddpg.export import export_onnx
    from sb3_pemaddpg.noise import AdaptiveGaussianNoise
    from sb3_pemaddpg.onnx_policy import OnnxPolicy
    from sb3_pemaddpg.pemaddpg import MADDPG, PEMADDPG, StopTrainingOnTotalEpisodes
    from sb3_pemaddpg.policies import AttentionPolicy, MlpPolicy, MultiAgentPolicy
