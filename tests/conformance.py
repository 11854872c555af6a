"""Every algorithm and configuration we ship, built the same small way, for the tests by concern
(test_save_load, test_deterministic, test_vec_normalize, test_set_env_and_resume)."""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from sb3_pemaddpg import MADDPG, MAPPO, PEMADDPG
from sb3_pemaddpg.common.agents_as_envs import make_agents_vec_env
from sb3_pemaddpg.common.env_adapter import make_stacked_vec_env
from sb3_pemaddpg.common.probe_envs import TargetActionProbe, TargetProbeEnv
from sb3_pemaddpg.ddpg import make_ddpg_baseline

#: Every algorithm and configuration we ship.
NAMES = ["PEMADDPG", "MADDPG", "MADDPG-twin", "DDPG", "MAPPO"]
#: Those with a replay buffer (and resumable checkpoints).
OFF_POLICY = ["PEMADDPG", "MADDPG", "MADDPG-twin", "DDPG"]
STACKED: dict[str, tuple[type[PEMADDPG], dict[str, Any]]] = {
    "PEMADDPG": (PEMADDPG, dict(policy_kwargs=dict(embed_dim=8, n_heads=2))),
    "MADDPG": (MADDPG, {}),
    "MADDPG-twin": (MADDPG, dict(twin_critics=True)),
}


def small(**extra: Any) -> dict[str, Any]:
    """Tiny networks; a new dict each time (SB3's DDPG writes ``n_critics`` into the dict it is given)."""
    return dict(net_arch=[8, 8], **extra)


def make_env(name: str, n_agents: int = 2, seed: int = 3) -> VecEnv:
    """The VecEnv ``name`` trains on: stacked copies for (PE-)MADDPG, agents as envs for DDPG and MAPPO."""
    if name in STACKED:
        return make_stacked_vec_env(
            lambda: TargetActionProbe(n_agents=n_agents, obs_dim=3, episode_length=5), n_envs=1, seed=seed
        )
    targets = tuple(float(t) for t in np.linspace(-0.5, 0.5, n_agents))
    mappo = name == "MAPPO"  # its actors tell the agents apart by id, its critic reads the global state
    return make_agents_vec_env(lambda: TargetProbeEnv(targets=targets), seed=seed, agent_id=mappo, global_state=mappo)


def build(name: str, seed: int = 0, vec_normalize: bool = False) -> BaseAlgorithm:
    """
    A small model of ``name`` (random warm-up of 20 steps, batches of 8), on its env, optionally under
    ``VecNormalize(norm_reward=False)``.
    """
    env = make_env(name)
    if vec_normalize:
        env = VecNormalize(env, norm_obs=True, norm_reward=False)
    if name in STACKED:
        cls, extra = STACKED[name]
        extra = {**extra, "policy_kwargs": small(**extra.get("policy_kwargs", {}))}
        return cls(env, seed=seed, learning_starts=20, batch_size=8, buffer_size=500, device="cpu", **extra)
    if name == "MAPPO":
        return MAPPO(env, n_steps=8, batch_size=8, n_epochs=2, seed=seed, device="cpu", policy_kwargs=small())
    model = make_ddpg_baseline(
        TargetProbeEnv,
        seed=seed,
        learning_starts=20,
        batch_size=8,
        buffer_size=500,
        device="cpu",
        policy_kwargs=small(),
    )
    model.set_env(env)
    return model


def off_policy(model: BaseAlgorithm) -> bool:
    return isinstance(model, OffPolicyAlgorithm)
