"""PE-MADDPG and MADDPG, with their ensemble actors and MLP / attention centralized critics."""

from sb3_pemaddpg.common.callbacks import StopTrainingOnTotalEpisodes  # its 0.1 path was this module
from sb3_pemaddpg.pemaddpg.pemaddpg import MADDPG, PEMADDPG
from sb3_pemaddpg.pemaddpg.policies import AttentionPolicy, MlpPolicy, MultiAgentPolicy

__all__ = ["MADDPG", "PEMADDPG", "AttentionPolicy", "MlpPolicy", "MultiAgentPolicy", "StopTrainingOnTotalEpisodes"]
