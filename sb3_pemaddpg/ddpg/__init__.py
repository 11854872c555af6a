"""The DDPG baseline (SB3's DDPG, one shared learner per agent)."""

from sb3_pemaddpg.ddpg.ddpg import make_ddpg_baseline

__all__ = ["make_ddpg_baseline"]
