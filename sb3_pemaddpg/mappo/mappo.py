"""
MAPPO: PPO with a shared decentralized actor and a centralized value function.

Paper: Yu et al. 2022, "The Surprising Effectiveness of PPO in Cooperative Multi-Agent Games"
(https://arxiv.org/abs/2103.01955). Code of the paper: https://github.com/marlbenchmark/on-policy

The agents are the sub-envs of an :class:`~sb3_pemaddpg.common.agents_as_envs.AgentsVecEnv` built with
``agent_id=True, global_state=True``, whose observations are ``[local obs, one-hot id, state]``: the
actor (shared by all agents) sees the local observation and the id only, the critic sees all of it
(the paper's agent-specific global state). The value function is trained on returns normalized by
running statistics (the paper's ``ValueNorm``) and its outputs are denormalized for GAE and
bootstrapping.
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar, cast

import numpy as np
import torch as th
from pettingzoo.utils.env import AECEnv, ParallelEnv
from stable_baselines3 import PPO
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.vec_env import VecEnv

from sb3_pemaddpg.common.agents_as_envs import AgentsVecEnv, make_agents_vec_env, unwrap_agents_vec_env
from sb3_pemaddpg.common.env_adapter import check_parallel_env
from sb3_pemaddpg.common.runtime import check_num_threads, cpu_training_settings
from sb3_pemaddpg.mappo.policies import MAPPOPolicy

SelfMAPPO = TypeVar("SelfMAPPO", bound="MAPPO")


class MAPPO(PPO):
    """
    Multi-Agent PPO (Yu et al. 2022) on an agents-as-envs VecEnv: one actor shared by all agents on
    local observation + one-hot agent id, a centralized value function on observation + global state +
    agent id, value normalization, GAE, policy and value clipping.

    The defaults are the paper's main settings: value normalization, GAE lambda 0.95, clip 0.2 (also for
    the value, in the normalized scale), entropy coefficient 0.01, Adam with learning rate 5e-4, ReLU
    MLPs ``[64, 64]`` with orthogonal init, gradient-norm clip 10, 2 minibatches. ``n_epochs=5`` is the
    paper's choice for hard tasks (it uses 15 on easy ones such as MPE; pass ``n_epochs=15`` there).
    Actor and critic share no parameter, so SB3's single Adam over both with ``vf_coef=1`` matches the
    paper's two Adams at the same rate, except that the gradient norm is clipped jointly. The value loss
    is a squared error (the paper's code defaults to a Huber loss).

    :param policy: ``"MlpPolicy"`` (:class:`MAPPOPolicy`) or a subclass of it. As a shortcut, the env may
        be passed here instead (``MAPPO(parallel_env)``)
    :param env: a PettingZoo ``ParallelEnv`` (one copy, wrapped for you) or a VecEnv made by
        :func:`~sb3_pemaddpg.common.agents_as_envs.make_agents_vec_env` with ``agent_id=True, global_state=True``
        (use it for several copies)
    :param learning_rate: learning rate of actor and critic, or a schedule
    :param n_steps: steps per sub-env (agent) and rollout; the rollout has ``n_steps * num_envs`` samples
    :param batch_size: minibatch size (``None``: the rollout split into 2 minibatches)
    :param n_epochs: passes over each rollout
    :param gamma: discount factor
    :param gae_lambda: GAE lambda
    :param clip_range: clipping of the probability ratio
    :param clip_range_vf: clipping of the value change, in the normalized scale (``None``: no clipping)
    :param ent_coef: entropy coefficient
    :param vf_coef: value loss coefficient
    :param max_grad_norm: the maximum norm of the gradient
    :param normalize_value: train the critic on returns normalized by running statistics
    :param num_threads: torch's intra-op threads during ``learn()`` on the CPU; ``None``: one, unless the
        caller chose a count (see :class:`~sb3_pemaddpg.PEMADDPG`'s ``num_threads``)
    :param flush_denormal: flush denormal floats to zero during ``learn()``
        (:func:`~sb3_pemaddpg.common.runtime.flush_denormals`)
    :param kwargs: the other keyword arguments of SB3's ``PPO``
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MAPPOPolicy}
    policy: MAPPOPolicy

    def __init__(
        self,
        policy: str | type[MAPPOPolicy] | ParallelEnv | VecEnv = "MlpPolicy",
        env: ParallelEnv | GymEnv | None = None,
        learning_rate: float | Schedule = 5e-4,
        n_steps: int = 400,
        batch_size: int | None = None,
        n_epochs: int = 5,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: float | Schedule = 0.2,
        clip_range_vf: float | Schedule | None = 0.2,
        ent_coef: float = 0.01,
        vf_coef: float = 1.0,
        max_grad_norm: float = 10.0,
        normalize_value: bool = True,
        num_threads: int | None = None,
        flush_denormal: bool = True,
        policy_kwargs: dict[str, Any] | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ):
        if env is None and not isinstance(policy, (str, type)):
            policy, env = "MlpPolicy", policy
        if env is None and _init_setup_model:
            raise ValueError("MAPPO needs an env: a PettingZoo ParallelEnv or an agents-as-envs VecEnv.")
        check_num_threads(num_threads)
        policy_kwargs = dict(policy_kwargs or {})
        if env is not None:
            env = self._agents_vec_env(env)
            policy_kwargs.setdefault("actor_obs_dim", cast(AgentsVecEnv, env.unwrapped).actor_obs_dim)
            if batch_size is None:
                batch_size = max(2, n_steps * env.num_envs // 2)
        super().__init__(
            cast("str | type[MAPPOPolicy]", policy),  # an env passed as `policy` was moved to `env` above
            env,  # type: ignore[arg-type]  # None when loading: SB3's `load` passes it, PPO's annotation omits it
            learning_rate=learning_rate,
            n_steps=n_steps,
            batch_size=batch_size if batch_size is not None else 64,
            n_epochs=n_epochs,
            gamma=gamma,
            gae_lambda=gae_lambda,
            clip_range=clip_range,
            clip_range_vf=clip_range_vf,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            policy_kwargs=policy_kwargs,
            _init_setup_model=False,
            **kwargs,
        )
        self.normalize_value = normalize_value
        self.num_threads, self.flush_denormal = num_threads, flush_denormal
        if _init_setup_model:
            self._setup_model()

    def learn(
        self: SelfMAPPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "PPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMAPPO:
        """PPO's ``learn``, on one CPU thread with denormals flushed (``num_threads``, ``flush_denormal``)."""
        with cpu_training_settings(self.device, self.num_threads, self.flush_denormal):
            return super().learn(
                total_timesteps=total_timesteps,
                callback=callback,
                log_interval=log_interval,
                tb_log_name=tb_log_name,
                reset_num_timesteps=reset_num_timesteps,
                progress_bar=progress_bar,
            )

    @staticmethod
    def _agents_vec_env(env: Any) -> VecEnv:
        """The agents-as-envs VecEnv for ``env``, built when ``env`` is a ParallelEnv, checked otherwise."""
        if isinstance(env, VecEnv):
            agents_env = unwrap_agents_vec_env(env)
            if agents_env is None or not (agents_env.agent_id and agents_env.global_state):
                raise ValueError(
                    "MAPPO needs the agents-as-envs VecEnv with agent ids and the global state: build it "
                    "with `make_agents_vec_env(env_fn, n_copies, agent_id=True, global_state=True)` or pass "
                    "the PettingZoo ParallelEnv itself."
                )
            return env
        if isinstance(env, (ParallelEnv, AECEnv)) or hasattr(env, "possible_agents"):
            check_parallel_env(env)
            return make_agents_vec_env(lambda: env, agent_id=True, global_state=True)
        raise TypeError(
            f"MAPPO is multi-agent: expected a PettingZoo ParallelEnv or an agents-as-envs VecEnv, got "
            f"{type(env).__name__}. Use SB3's PPO for a single-agent env."
        )

    def train(self) -> None:
        """Normalize the value targets (and the values they were collected with), then PPO's update."""
        if self.normalize_value:
            normalizer = self.policy.value_normalizer
            buffer = self.rollout_buffer

            def to_tensor(array: np.ndarray) -> th.Tensor:
                return th.as_tensor(array, device=self.device)

            # The stored values are the critic's raw outputs denormalized with the statistics of
            # collection time: normalize them back with those, before the update (value clipping
            # compares the critic's new raw outputs to them).
            buffer.values = normalizer.normalize(to_tensor(buffer.values)).cpu().numpy()
            normalizer.update(to_tensor(buffer.returns))
            buffer.returns = normalizer.normalize(to_tensor(buffer.returns)).cpu().numpy()
            mean, std = normalizer.mean_std()
            self.logger.record("train/value_norm_mean", mean.item())
            self.logger.record("train/value_norm_std", std.item())
        # PPO's loss reads the critic's raw outputs (`evaluate_actions`), now in the targets' scale.
        super().train()
