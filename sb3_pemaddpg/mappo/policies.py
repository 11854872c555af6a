"""The MAPPO policy: a decentralized actor on the local observation and agent id, a centralized critic on
all of it, and the value normalizer of the MAPPO paper (``ValueNorm``)."""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import FlattenExtractor, create_mlp
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

__all__ = ["MAPPOExtractor", "MAPPOPolicy", "ValueNormalizer"]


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
        obs_dim = int(np.prod(cast(tuple[int, ...], observation_space.shape)))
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
        # SB3 types `mlp_extractor` as MlpExtractor, but takes any module with its latent dims and forward_actor/critic.
        self.mlp_extractor = MAPPOExtractor(  # type: ignore[assignment]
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

    def predict_values(self, obs: PyTorchObs) -> th.Tensor:
        return self.value_normalizer.denormalize(super().predict_values(obs))
