"""Policies of PE-MADDPG: batched per-agent actors, and MLP or attention centralized critics.

Every agent's network is one member of an ensemble whose weights are stacked, so one forward (or
backward) pass for all agents costs one batched matmul per layer, never a Python loop over agents.
Tensors use the layout ``(batch, n_agents, dim)``; ensembles take ``(n_members, batch, dim)``.
"""

from __future__ import annotations

import copy
import math
from typing import Any, cast

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

_FUSED_ADAM_ON_CPU = tuple(int(part) for part in th.__version__.split(".")[:2]) >= (2, 4)


class EnsembleLinear(nn.Module):
    """
    ``n_members`` independent linear layers applied in one batched matmul.

    :param n_members: the number of independent layers (e.g. one per agent)
    :param in_features: the input width
    :param out_features: the output width
    :param weights_init_std: the std of the normal weight init (biases start at zero); ``None`` keeps
        PyTorch's default ``nn.Linear`` init
    """

    def __init__(self, n_members: int, in_features: int, out_features: int, weights_init_std: float | None = 0.1):
        super().__init__()
        self.n_members, self.in_features, self.out_features = n_members, in_features, out_features
        # True: computed in fp32 even under autocast (the critics' Q outputs, whose errors are the priorities).
        self.full_precision = False
        self.weight = nn.Parameter(th.empty(n_members, in_features, out_features))
        self.bias = nn.Parameter(th.empty(n_members, 1, out_features))
        if weights_init_std is None:
            bound = 1 / math.sqrt(in_features)
            nn.init.uniform_(self.weight, -bound, bound)
            nn.init.uniform_(self.bias, -bound, bound)
        else:
            nn.init.normal_(self.weight, 0.0, weights_init_std)
            nn.init.zeros_(self.bias)

    def forward(self, x: th.Tensor) -> th.Tensor:
        """
        :param x: shape ``(n_members, batch, in_features)``, or ``(batch, in_features)`` to feed the same
            input to every member
        :return: shape ``(n_members, batch, out_features)``
        """
        if self.full_precision and th.is_autocast_enabled(x.device.type):
            with th.autocast(x.device.type, enabled=False):
                return self._linear(x.float())
        return self._linear(x)

    def _linear(self, x: th.Tensor) -> th.Tensor:
        if x.dim() == 2:
            return th.matmul(x, self.weight) + self.bias
        return th.baddbmm(self.bias, x, self.weight)

    def extra_repr(self) -> str:
        return f"n_members={self.n_members}, in_features={self.in_features}, out_features={self.out_features}"


class EnsembleMLP(nn.Sequential):
    """
    A stack of :class:`EnsembleLinear` layers: ``n_members`` independent MLPs evaluated together.

    :param n_members: the number of independent MLPs
    :param in_dim: the input width
    :param net_arch: the hidden layer widths
    :param out_dim: the output width
    :param activation_fn: the hidden activation
    :param output_activation: an activation for the output (``None``: linear)
    :param weights_init_std: see :class:`EnsembleLinear`
    """

    def __init__(
        self,
        n_members: int,
        in_dim: int,
        net_arch: list[int],
        out_dim: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        output_activation: type[nn.Module] | None = None,
        weights_init_std: float | None = 0.1,
    ):
        layers: list[nn.Module] = []
        widths = [in_dim, *net_arch]
        for width_in, width_out in zip(widths[:-1], widths[1:]):
            layers += [EnsembleLinear(n_members, width_in, width_out, weights_init_std), activation_fn()]
        layers.append(EnsembleLinear(n_members, widths[-1], out_dim, weights_init_std))
        if output_activation is not None:
            layers.append(output_activation())
        super().__init__(*layers)
        self.n_members = n_members
        self.n_linear_modules = len(layers) - (output_activation is not None)

    def pre_activation(self, x: th.Tensor) -> th.Tensor:
        """
        The output before the output activation.

        :param x: as in :meth:`EnsembleLinear.forward`
        :return: shape ``(n_members, batch, out_dim)``
        """
        for module in list(self)[: self.n_linear_modules]:
            x = module(x)
        return x


def _per_agent(ensemble: EnsembleMLP, x: th.Tensor, pre_activation: bool = False) -> th.Tensor:
    """
    Apply an ensemble with one member per agent (or one member shared by all) to per-agent inputs.

    :param ensemble: ``n_agents`` members, or a single shared member
    :param x: shape ``(n_agents, batch, dim)``
    :param pre_activation: stop before the ensemble's output activation
    :return: shape ``(n_agents, batch, out_dim)``
    """
    apply = ensemble.pre_activation if pre_activation else ensemble
    n_agents, batch = x.shape[:2]
    if ensemble.n_members == 1 and n_agents > 1:
        return apply(x.reshape(1, n_agents * batch, -1)).reshape(n_agents, batch, -1)
    return apply(x)


class MultiAgentActor(nn.Module):
    """
    The deterministic actors ``mu_i(o_i)`` of all agents, Tanh outputs in ``[-1, 1]``.

    :param n_agents: the number of agents
    :param obs_dim: one agent's observation width
    :param action_dim: one agent's action width
    :param net_arch: the hidden widths
    :param activation_fn: the hidden activation
    :param share_parameters: one actor for all agents (they should be told apart by their observation)
    :param weights_init_std: see :class:`EnsembleLinear`
    """

    #: Set by :class:`MultiAgentPolicy` (SB3's TD3 keeps its actor optimizer on the actor too).
    optimizer: th.optim.Optimizer

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        share_parameters: bool = False,
        weights_init_std: float | None = 0.1,
    ):
        super().__init__()
        self.n_agents = n_agents
        self.mu = EnsembleMLP(
            1 if share_parameters else n_agents, obs_dim, net_arch, action_dim, activation_fn, nn.Tanh, weights_init_std
        )

    def pre_activation(self, obs: th.Tensor) -> th.Tensor:
        """
        The actions before the output Tanh (what a saturation penalty acts on).

        :param obs: shape ``(batch, n_agents, obs_dim)``
        :return: shape ``(batch, n_agents, action_dim)``
        """
        return _per_agent(self.mu, obs.transpose(0, 1), pre_activation=True).transpose(0, 1)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        """
        :param obs: shape ``(batch, n_agents, obs_dim)``
        :return: actions in ``[-1, 1]``, shape ``(batch, n_agents, action_dim)``
        """
        return th.tanh(self.pre_activation(obs))


class MlpCentralCritic(nn.Module):
    """
    MADDPG's centralized critics: ``Q_i(o_1..o_N, a_1..a_N)``, one MLP per agent on the joint
    observations and actions.

    :param n_agents: the number of agents
    :param obs_dim: one agent's observation width
    :param action_dim: one agent's action width
    :param net_arch: the hidden widths
    :param activation_fn: the hidden activation
    :param share_heads: one critic for all agents; a one-hot agent id is then appended to its input
        (the joint input alone is the same for every agent)
    :param weights_init_std: see :class:`EnsembleLinear`
    """

    #: Set by :class:`MultiAgentPolicy` (one optimizer for both critics with ``n_critics=2``).
    optimizer: th.optim.Optimizer
    agent_ids: th.Tensor

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        share_heads: bool = False,
        weights_init_std: float | None = 0.1,
    ):
        super().__init__()
        self.n_agents, self.share_heads = n_agents, share_heads
        in_dim = n_agents * (obs_dim + action_dim) + (n_agents if share_heads else 0)
        self.q = EnsembleMLP(1 if share_heads else n_agents, in_dim, net_arch, 1, activation_fn, None, weights_init_std)
        cast(EnsembleLinear, self.q[-1]).full_precision = True
        self.register_buffer("agent_ids", th.eye(n_agents), persistent=False)

    def _q_values(self, obs: th.Tensor, joint_actions: th.Tensor) -> th.Tensor:
        """
        :param obs: shape ``(batch, n_agents, obs_dim)``
        :param joint_actions: the joint action each critic is evaluated on,
            shape ``(n_agents, batch, n_agents * act_dim)``
        :return: shape ``(batch, n_agents)``
        """
        batch = obs.shape[0]
        inputs = [obs.reshape(1, batch, -1).expand(self.n_agents, -1, -1), joint_actions]
        if self.share_heads:
            inputs.append(self.agent_ids[:, None, :].expand(-1, batch, -1))
        return _per_agent(self.q, th.cat(inputs, dim=-1)).squeeze(-1).transpose(0, 1)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        :param obs: shape ``(batch, n_agents, obs_dim)``
        :param actions: shape ``(batch, n_agents, act_dim)``
        :return: every agent's Q value, shape ``(batch, n_agents)``
        """
        joint = actions.reshape(1, actions.shape[0], -1).expand(self.n_agents, -1, -1)
        return self._q_values(obs, joint)

    def q_with_own_actions(self, obs: th.Tensor, actions: th.Tensor, own_actions: th.Tensor) -> th.Tensor:
        """
        ``Q_i`` with agent i's action replaced by ``own_actions[:, i]`` and the others' kept: the input of
        agent i's deterministic policy gradient. Costs ``n_agents x batch`` rows, not ``n_agents^2 x batch``.

        :param obs: shape ``(batch, n_agents, obs_dim)``
        :param actions: the stored actions, shape ``(batch, n_agents, act_dim)``
        :param own_actions: the actors' actions, shape ``(batch, n_agents, act_dim)``
        :return: shape ``(batch, n_agents)``
        """
        batch = obs.shape[0]
        own_slot = self.agent_ids.bool()[:, None, :, None]  # (critic i, 1, slot j, 1): slot j == i
        joint = th.where(own_slot, own_actions.unsqueeze(0), actions.unsqueeze(0))
        return self._q_values(obs, joint.reshape(self.n_agents, batch, -1))


class AttentionCentralCritic(nn.Module):
    """
    PE-MADDPG's attention-enhanced centralized critic (section 3.4). Every agent's observation and action
    are embedded by one shared layer, ``e_j = relu(W [o_j; a_j])``; agent i attends to the other agents
    (multi-head attention, query ``e_i``, keys and values ``e_j``, ``j != i``: self is masked) to get a
    context ``x_i``; its head gives ``Q_i = head_i([e_i; x_i])``. The embedding and attention are shared,
    so only the per-agent heads grow with the number of agents (none with ``share_heads``).

    :param n_agents: the number of agents
    :param obs_dim: one agent's observation width
    :param action_dim: one agent's action width
    :param net_arch: the hidden widths of the heads
    :param activation_fn: the hidden activation of the heads
    :param embed_dim: the embedding width (divisible by ``n_heads``)
    :param n_heads: the number of attention heads
    :param share_heads: one head for all agents
    :param weights_init_std: see :class:`EnsembleLinear` (the heads); the embedding and attention
        projections keep PyTorch's default init
    """

    #: Set by :class:`MultiAgentPolicy` (one optimizer for both critics with ``n_critics=2``).
    optimizer: th.optim.Optimizer
    others_mask: th.Tensor

    def __init__(
        self,
        n_agents: int,
        obs_dim: int,
        action_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        embed_dim: int = 128,
        n_heads: int = 4,
        share_heads: bool = False,
        weights_init_std: float | None = 0.1,
    ):
        super().__init__()
        if embed_dim % n_heads != 0:
            raise ValueError(f"embed_dim={embed_dim} must be divisible by n_heads={n_heads}.")
        self.n_agents, self.embed_dim, self.n_heads = n_agents, embed_dim, n_heads
        self.embed = nn.Sequential(nn.Linear(obs_dim + action_dim, embed_dim), nn.ReLU())
        self.query = nn.Linear(embed_dim, embed_dim)
        self.key_value = nn.Linear(embed_dim, 2 * embed_dim)
        self.attention_out = nn.Linear(embed_dim, embed_dim)
        self.heads = EnsembleMLP(
            1 if share_heads else n_agents, 2 * embed_dim, net_arch, 1, activation_fn, None, weights_init_std
        )
        cast(EnsembleLinear, self.heads[-1]).full_precision = True
        # True where agent i may attend to agent j: everyone but itself.
        self.register_buffer("others_mask", ~th.eye(n_agents, dtype=th.bool), persistent=False)

    def embed_agents(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        :param obs: shape ``(batch, n_agents, obs_dim)``
        :param actions: shape ``(batch, n_agents, act_dim)``
        :return: the embeddings ``e``, shape ``(batch, n_agents, embed_dim)``
        """
        return self.embed(th.cat([obs, actions], dim=-1))

    def _keys_values(self, embeddings: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        batch = embeddings.shape[0]
        head_dim = self.embed_dim // self.n_heads
        kv = self.key_value(embeddings).view(batch, 1, self.n_agents, 2, self.n_heads, head_dim)
        return kv[:, :, :, 0], kv[:, :, :, 1]

    def _attend(self, embeddings: th.Tensor, key: th.Tensor, value: th.Tensor) -> th.Tensor:
        batch = embeddings.shape[0]
        if self.n_agents == 1:  # nobody to attend to
            return th.zeros_like(embeddings)
        head_dim = self.embed_dim // self.n_heads
        query = self.query(embeddings).view(batch, self.n_agents, 1, self.n_heads, head_dim)
        # With a handful of agents, broadcast products beat batched matmuls of 3x3 tiles (and SDPA).
        scores = (query * key).sum(-1) * head_dim**-0.5  # (batch, agent i, agent j, heads)
        weights = th.softmax(scores.masked_fill(~self.others_mask[:, :, None], float("-inf")), dim=2)
        context = (weights.unsqueeze(-1) * value).sum(2)  # (batch, agent i, heads, head_dim)
        return self.attention_out(context.reshape(batch, self.n_agents, self.embed_dim))

    def attend(self, embeddings: th.Tensor, key_embeddings: th.Tensor | None = None) -> th.Tensor:
        """
        :param embeddings: the queries' embeddings ``e_i``, shape ``(batch, n_agents, embed_dim)``
        :param key_embeddings: the embeddings the keys and values come from (default: ``embeddings``)
        :return: each agent's context over the other agents, shape ``(batch, n_agents, embed_dim)``
        """
        keys_from = embeddings if key_embeddings is None else key_embeddings
        return self._attend(embeddings, *self._keys_values(keys_from))

    def _heads(self, embeddings: th.Tensor, context: th.Tensor) -> th.Tensor:
        features = th.cat([embeddings, context], dim=-1).transpose(0, 1)  # (n_agents, batch, 2 embed)
        return _per_agent(self.heads, features).squeeze(-1).transpose(0, 1)

    def forward(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """
        :param obs: shape ``(batch, n_agents, obs_dim)``
        :param actions: shape ``(batch, n_agents, act_dim)``
        :return: every agent's Q value, shape ``(batch, n_agents)``
        """
        embeddings = self.embed_agents(obs, actions)
        return self._heads(embeddings, self.attend(embeddings))

    def q_with_own_actions(self, obs: th.Tensor, actions: th.Tensor, own_actions: th.Tensor) -> th.Tensor:
        """
        ``Q_i`` with agent i's action replaced by ``own_actions[:, i]`` and the others' kept. Since agent i
        does not attend to itself, the keys and values it sees (the other agents' embeddings) do not depend
        on its own action: they are computed once from the stored actions, without gradient, and only the
        agents' own embeddings (and so their queries) are recomputed.

        :param obs: shape ``(batch, n_agents, obs_dim)``
        :param actions: the stored actions, shape ``(batch, n_agents, act_dim)``
        :param own_actions: the actors' actions, shape ``(batch, n_agents, act_dim)``
        :return: shape ``(batch, n_agents)``
        """
        with th.no_grad():
            key, value = self._keys_values(self.embed_agents(obs, actions))
        own = self.embed_agents(obs, own_actions)
        return self._heads(own, self._attend(own, key, value))


class MultiAgentPolicy(BasePolicy):
    """
    The actors and centralized critics of (PE-)MADDPG with their target networks.

    :param observation_space: the stacked observation space ``Box(n_agents, obs_dim)``
    :param action_space: the stacked action space ``Box(n_agents, act_dim)``
    :param lr_schedule: the actors' learning rate schedule
    :param critic_lr_schedule: the critics' learning rate schedule (default: ``lr_schedule``)
    :param net_arch: hidden widths of actors and critic heads: a list, or
        ``dict(pi=[...], qf=[...])``
    :param activation_fn: the hidden activation
    :param critic_type: ``"attention"`` (PE-MADDPG) or ``"mlp"`` (MADDPG's joint-input critic)
    :param embed_dim: the attention critic's embedding width
    :param n_heads: the attention critic's number of heads
    :param share_actor_parameters: one actor network for all agents
    :param share_critic_heads: one critic head for all agents
    :param weights_init_std: the std of the normal init of actor and critic-head weights (the paper: 0.1);
        ``None`` for PyTorch's default init
    :param n_critics: 1, or 2 for twin critics (MATD3: ``critic`` and ``critic_twin``, independently
        initialized, trained by one optimizer; the TD target takes the smaller of their two target values)
    :param normalize_images: unused (accepted for SB3 compatibility: observations are vectors)
    :param optimizer_class: the optimizer class
    :param optimizer_kwargs: its keyword arguments (Adam/AdamW default to ``foreach=True``)
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        critic_lr_schedule: Schedule | None = None,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        critic_type: str = "attention",
        embed_dim: int = 128,
        n_heads: int = 4,
        share_actor_parameters: bool = False,
        share_critic_heads: bool = False,
        weights_init_std: float | None = 0.1,
        n_critics: int = 1,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ):
        optimizer_kwargs = dict(optimizer_kwargs or {})
        if optimizer_class in (th.optim.Adam, th.optim.AdamW) and not {"foreach", "fused"} & set(optimizer_kwargs):
            # Fused Adam (one kernel for all tensors; on CPU since torch 2.4) measured 3x faster than
            # foreach on these networks; older torch falls back to foreach.
            optimizer_kwargs["fused" if _FUSED_ADAM_ON_CPU else "foreach"] = True
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            squash_output=True,
            normalize_images=normalize_images,
        )
        if len(observation_space.shape) != 2 or len(action_space.shape) != 2:
            raise ValueError(
                "MultiAgentPolicy needs stacked spaces Box(n_agents, obs_dim) and Box(n_agents, act_dim), got "
                f"{observation_space.shape} and {action_space.shape}."
            )
        if critic_type not in ("attention", "mlp"):
            raise ValueError(f"Unknown critic_type {critic_type!r}; choose 'attention' or 'mlp'.")
        if n_critics not in (1, 2):
            raise ValueError(f"n_critics must be 1 (MADDPG) or 2 (twin critics, MATD3), got {n_critics}.")
        if net_arch is None:
            net_arch = [256, 256]
        if isinstance(net_arch, dict):
            unknown = set(net_arch) - {"pi", "qf"}
            if unknown:
                raise ValueError(f"Unknown net_arch keys {sorted(unknown)}; use dict(pi=[...], qf=[...]).")
            actor_arch, critic_arch = list(net_arch.get("pi", [256, 256])), list(net_arch.get("qf", [256, 256]))
        else:
            actor_arch = critic_arch = list(net_arch)
        self.n_agents, self.obs_dim = observation_space.shape
        self.action_dim = action_space.shape[1]
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self.critic_type = critic_type
        self.embed_dim, self.n_heads = embed_dim, n_heads
        self.share_actor_parameters, self.share_critic_heads = share_actor_parameters, share_critic_heads
        self.weights_init_std = weights_init_std
        self.critic_lr_schedule = critic_lr_schedule or lr_schedule

        self.actor = MultiAgentActor(
            self.n_agents,
            self.obs_dim,
            self.action_dim,
            actor_arch,
            activation_fn,
            share_actor_parameters,
            weights_init_std,
        )
        self.n_critics = n_critics
        self.critic = self._make_critic(critic_arch)
        # Twin critic (MATD3): its own initialization, so that the two estimates' errors differ.
        self.critic_twin = self._make_critic(critic_arch) if n_critics == 2 else None
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_target = copy.deepcopy(self.critic)
        self.critic_twin_target = copy.deepcopy(self.critic_twin) if n_critics == 2 else None
        for target in (self.actor_target, self.critic_target, self.critic_twin_target):
            if target is not None:
                target.requires_grad_(False)
                target.train(False)
        self.actor.optimizer = self.optimizer_class(
            self.actor.parameters(),
            lr=lr_schedule(1),  # type: ignore[call-arg]
            **self.optimizer_kwargs,
        )
        # One optimizer for both critics (their losses are summed), kept on `critic` as SB3's TD3 does.
        self.critic.optimizer = self.optimizer_class(
            self.critic_parameters(),
            lr=self.critic_lr_schedule(1),  # type: ignore[call-arg]
            **self.optimizer_kwargs,
        )

    def _make_critic(self, net_arch: list[int]) -> MlpCentralCritic | AttentionCentralCritic:
        if self.critic_type == "attention":
            return AttentionCentralCritic(
                self.n_agents,
                self.obs_dim,
                self.action_dim,
                net_arch,
                self.activation_fn,
                self.embed_dim,
                self.n_heads,
                self.share_critic_heads,
                self.weights_init_std,
            )
        return MlpCentralCritic(
            self.n_agents,
            self.obs_dim,
            self.action_dim,
            net_arch,
            self.activation_fn,
            self.share_critic_heads,
            self.weights_init_std,
        )

    def critic_parameters(self) -> list[nn.Parameter]:
        """The parameters of the critic and, with ``n_critics=2``, of its twin (what the critic optimizer steps)."""
        params = list(self.critic.parameters())
        if self.critic_twin is not None:
            params += list(self.critic_twin.parameters())
        return params

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                activation_fn=self.activation_fn,
                critic_type=self.critic_type,
                embed_dim=self.embed_dim,
                n_heads=self.n_heads,
                share_actor_parameters=self.share_actor_parameters,
                share_critic_heads=self.share_critic_heads,
                weights_init_std=self.weights_init_std,
                n_critics=self.n_critics,
                # As SB3's own policies: the optimizers' schedules are not needed to load the policy alone
                # (`policy.save()` / `Policy.load()`), and a lambda schedule would not pickle.
                lr_schedule=self._dummy_schedule,
                critic_lr_schedule=self._dummy_schedule,
            )
        )
        return data

    def forward(self, observation: th.Tensor, deterministic: bool = True) -> th.Tensor:
        return self._predict(observation, deterministic=deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        """
        :param observation: shape ``(n_envs, n_agents, obs_dim)``
        :param deterministic: unused: the actors are deterministic (exploration noise is the algorithm's)
        :return: actions in ``[-1, 1]``, shape ``(n_envs, n_agents, act_dim)``
        """
        return self.actor(cast(th.Tensor, observation).float())  # a Box space: always a tensor

    def critic_target_parameters(self) -> list[nn.Parameter]:
        """The target critic's parameters and, with ``n_critics=2``, its twin's (matching :meth:`critic_parameters`)."""
        params = list(self.critic_target.parameters())
        if self.critic_twin_target is not None:
            params += list(self.critic_twin_target.parameters())
        return params

    # Without no_grad the in-place update records autograd history on the targets (the online parameters
    # require grad): each update chained one more node onto every target tensor, so memory grew by
    # ~6 KB per update without bound (MADDPG on mpe2: 6.4 MB per 1 000 updates) and the targets became
    # non-leaf tensors that require grad.
    @th.no_grad()
    def soft_update_targets(self, tau: float, critics_only: bool = False) -> None:
        """
        Polyak-average the target networks towards the online ones: ``target <- (1 - tau) target + tau online``.

        :param tau: the soft update coefficient
        :param critics_only: update only the target critics (the critic warm-up before the actors train)
        """
        targets, online = self.critic_target_parameters(), self.critic_parameters()
        if not critics_only:
            targets += list(self.actor_target.parameters())
            online += list(self.actor.parameters())
        # The stub wants list[Tensor] (invariant); a list of Parameters is one.
        th._foreach_lerp_(cast(list[th.Tensor], targets), cast(list[th.Tensor], online), tau)

    def set_training_mode(self, mode: bool) -> None:
        self.actor.train(mode)
        self.critic.train(mode)
        if self.critic_twin is not None:
            self.critic_twin.train(mode)
        self.training = mode


class AttentionPolicy(MultiAgentPolicy):
    """PE-MADDPG's policy: per-agent actors and the attention-enhanced centralized critic."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("critic_type", "attention")
        super().__init__(*args, **kwargs)


class MlpPolicy(MultiAgentPolicy):
    """MADDPG's policy: per-agent actors and MLP critics on the joint observations and actions."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("critic_type", "mlp")
        super().__init__(*args, **kwargs)
