"""sb3-pemaddpg: PE-MADDPG and MADDPG for Stable-Baselines3 on PettingZoo parallel envs."""

from sb3_pemaddpg.buffers import MultiAgentReplayBuffer, PrioritizedMultiAgentReplayBuffer, SumTree
from sb3_pemaddpg.env_adapter import ParallelEnvToGymEnv, make_stacked_vec_env
from sb3_pemaddpg.noise import AdaptiveGaussianNoise
from sb3_pemaddpg.pemaddpg import MADDPG, PEMADDPG, StopTrainingOnTotalEpisodes
from sb3_pemaddpg.policies import AttentionPolicy, MlpPolicy, MultiAgentPolicy

__version__ = "0.1.0"

__all__ = [
    "MADDPG",
    "PEMADDPG",
    "AdaptiveGaussianNoise",
    "AttentionPolicy",
    "MlpPolicy",
    "MultiAgentPolicy",
    "MultiAgentReplayBuffer",
    "ParallelEnvToGymEnv",
    "PrioritizedMultiAgentReplayBuffer",
    "StopTrainingOnTotalEpisodes",
    "SumTree",
    "make_stacked_vec_env",
]
