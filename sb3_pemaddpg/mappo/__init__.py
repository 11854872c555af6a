"""MAPPO (Yu et al. 2022): a shared decentralized actor and a centralized value function, on agents-as-envs."""

from sb3_pemaddpg.mappo.mappo import MAPPO
from sb3_pemaddpg.mappo.policies import MAPPOExtractor, MAPPOPolicy, ValueNormalizer

__all__ = ["MAPPO", "MAPPOExtractor", "MAPPOPolicy", "ValueNormalizer"]
