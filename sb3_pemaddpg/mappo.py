"""
MAPPO: PPO with a shared decentralized actor and a centralized value function.

Paper: Yu et al. 2022, "The Surprising Effectiveness of PPO in Cooperative Multi-Agent Games"
(https://arxiv.org/abs/2103.01955). Code of the paper: https://github.com/marlbenchmark/on-policy

The agents are the sub-envs of an :class:`~sb3_pemaddpg.agents_as_envs.AgentsVecEnv` built with
``agent_id=True, global_state=True``, whose observations are ``[local obs, one-hot id, state]``: the
actor (shared by all agents) sees the local observation and the id only, the critic sees all of it
(the paper's agent-specific global state). The value function is trained on returns normalized by
running statistics (the paper's ``ValueNorm``) and its outputs are denormalized for GAE and
bootstrapping.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from pettingzoo.utils.env import AECEnv, ParallelEnv
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.torch_layers import FlattenExtractor, create_mlp
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from sb3_pemaddpg.agents_as_envs import make_agents_vec_env, unwrap_agents_vec_env
from sb3_pemaddpg.env_adapter import check_parallel_env


class ValueNormalizer(nn.Module):
    """
    Running mean and standard deviation of the value targets (the MAPPO paper's ``ValueNorm``): debiased
    exponential moving averages of the mean and mean square, one update per batch.

    It is the identity until its first update. Its statistics are buffers, so they are saved with the
    policy's ``state_dict``.

    :param beta: weight of the past in the moving averages (the paper: ``0.99999``, close to a plain
        average over all batches seen)
    :param epsilon: lower bound of the debiasing term
    :param min_var: lower bound of the variance
    """

    running_mean: th.Tensor
    running_mean_sq: th.Tensor
    debiasing_term: th.Tensor

    def __init__(self, beta: float = 0.99999, epsilon: float = 1e-5, min_var: float = 1e-2):
        super().__init__()
        self.beta = beta
        self.epsilon = epsilon
        self.min_var = min_var
        self.register_buffer("running_mean", th.zeros(()))
        self.register_buffer("running_mean_sq", th.zeros(()))
        self.register_buffer("debiasing_term", th.zeros(()))

    def mean_std(self) -> tuple[th.Tensor, th.Tensor]:
        """:return: the debiased mean and standard deviation (``0`` and ``1`` before the first update)"""
        debias = self.debiasing_term.clamp(min=self.epsilon)
        mean = self.running_mean / debias
        var = (self.running_mean_sq / debias - mean**2).clamp(min=self.min_var)
        updated = self.debiasing_term > 0  # a tensor test: no device synchronization
        return th.where(updated, mean, 0.0), th.where(updated, var.sqrt(), 1.0)

    @th.no_grad()
    def update(self, values: th.Tensor) -> None:
        """:param values: a batch of value targets, any shape"""
        values = values.float()
        self.running_mean.mul_(self.beta).add_(values.mean() * (1.0 - self.beta))
        self.running_mean_sq.mul_(self.beta).add_(values.square().mean() * (1.0 - self.beta))
        self.debiasing_term.mul_(self.beta).add_(1.0 - self.beta)

    def normalize(self, values: th.Tensor) -> th.Tensor:
        mean, std = self.mean_std()
        return (values - mean) / std

    def denormalize(self, values: th.Tensor) -> th.Tensor:
        mean, std = self.mean_std()
        return values * std + mean


class MAPPOExtractor(nn.Module):
    """
    The actor's and the critic's hidden layers: the actor reads only the first ``actor_obs_dim``
    features (local observation and agent id), the critic reads them all (and the global state).

    :param feature_dim: number of input features (the whole observation)
    :param actor_obs_dim: number of leading features the actor sees
    :param net_arch: hidden layers, a list for both or ``dict(pi=[...], vf=[...])``
    :param activation_fn: the activation function
    :param device: the torch device
    """

    def __init__(
        self,
        feature_dim: int,
        actor_obs_dim: int,
        net_arch: list[int] | dict[str, list[int]],
        activation_fn: type[nn.Module],
        device: th.device | str = "auto",
    ):
        super().__init__()
        if not 0 < actor_obs_dim <= feature_dim:
            raise ValueError(
                f"actor_obs_dim={actor_obs_dim} must be in [1, {feature_dim}] (the observation size); it is "
                "the number of leading observation features (local obs + agent id) the actor sees."
            )
        if isinstance(net_arch, dict):
            pi_arch, vf_arch = list(net_arch.get("pi", [])), list(net_arch.get("vf", []))
        else:
            pi_arch, vf_arch = list(net_arch), list(net_arch)
        self.actor_obs_dim = actor_obs_dim
        self.policy_net = nn.Sequential(*create_mlp(actor_obs_dim, 0, pi_arch, activation_fn)).to(device)
        self.value_net = nn.Sequential(*create_mlp(feature_dim, 0, vf_arch, activation_fn)).to(device)
        self.latent_dim_pi = pi_arch[-1] if pi_arch else actor_obs_dim
        self.latent_dim_vf = vf_arch[-1] if vf_arch else feature_dim

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return self.policy_net(features[..., : self.actor_obs_dim])

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        return self.value_net(features)


class MAPPOPolicy(ActorCriticPolicy):
    """
    Actor-critic policy of MAPPO: a Gaussian actor on the first ``actor_obs_dim`` observation features
    (local observation + one-hot agent id), a value function on the whole observation (+ global state),
    no shared layers, orthogonal initialization, and a :class:`ValueNormalizer`.

    ``forward`` and ``predict_values`` return values in the scale of the returns (denormalized), as GAE
    and bootstrapping need; ``evaluate_actions``, used only by the training loss, returns the critic's
    raw outputs, in the normalized scale of its targets.

    :param observation_space: the observation space, ``Box(obs_dim [+ n_agents] + state_dim,)``
    :param action_space: the action space
    :param lr_schedule: learning rate schedule
    :param net_arch: hidden layers of actor and critic, a list for both or ``dict(pi=[...], vf=[...])``
        (default: the paper's ``[64, 64]`` each)
    :param activation_fn: the activation function (default: the paper's ReLU)
    :param actor_obs_dim: number of leading observation features the actor sees (``None``: all)
    :param kwargs: the other keyword arguments of ``ActorCriticPolicy``
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        actor_obs_dim: int | None = None,
        **kwargs: Any,
    ):
        if kwargs.get("features_extractor_class", FlattenExtractor) is not FlattenExtractor:
            raise ValueError(
                "MAPPOPolicy slices the flat observation (actor: its first `actor_obs_dim` features), so it "
                "needs the default FlattenExtractor; remove `features_extractor_class` from policy_kwargs."
            )
        # Read by `_build_mlp_extractor`, which the parent's constructor calls.
        obs_dim = int(np.prod(observation_space.shape))
        self.actor_obs_dim = actor_obs_dim if actor_obs_dim is not None else obs_dim
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch if net_arch is not None else dict(pi=[64, 64], vf=[64, 64]),
            activation_fn=activation_fn,
            **kwargs,
        )
        self.value_normalizer = ValueNormalizer()

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = MAPPOExtractor(
            self.features_dim,
            actor_obs_dim=self.actor_obs_dim,
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            device=self.device,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(actor_obs_dim=self.actor_obs_dim)
        return data

    def forward(self, obs: th.Tensor, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        actions, values, log_prob = super().forward(obs, deterministic)
        return actions, self.value_normalizer.denormalize(values), log_prob

    def predict_values(self, obs: th.Tensor) -> th.Tensor:
        return self.value_normalizer.denormalize(super().predict_values(obs))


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
        :func:`~sb3_pemaddpg.agents_as_envs.make_agents_vec_env` with ``agent_id=True, global_state=True``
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
        policy_kwargs: dict[str, Any] | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ):
        if env is None and not isinstance(policy, (str, type)):
            policy, env = "MlpPolicy", policy
        if env is None and _init_setup_model:
            raise ValueError("MAPPO needs an env: a PettingZoo ParallelEnv or an agents-as-envs VecEnv.")
        policy_kwargs = dict(policy_kwargs or {})
        if env is not None:
            env = self._agents_vec_env(env)
            policy_kwargs.setdefault("actor_obs_dim", env.unwrapped.actor_obs_dim)
            if batch_size is None:
                batch_size = max(2, n_steps * env.num_envs // 2)
        super().__init__(
            policy,
            env,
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
        if _init_setup_model:
            self._setup_model()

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
