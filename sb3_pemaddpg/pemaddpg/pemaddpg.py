"""PE-MADDPG and MADDPG as Stable-Baselines3 off-policy algorithms."""

from __future__ import annotations

import warnings
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, update_learning_rate
from stable_baselines3.common.vec_env import VecEnv

from sb3_pemaddpg.common.buffers import (
    MultiAgentReplayBuffer,
    MultiAgentReplayBufferSamples,
    PrioritizedMultiAgentReplayBuffer,
)
from sb3_pemaddpg.common.callbacks import StopTrainingOnTotalEpisodes
from sb3_pemaddpg.common.env_adapter import is_stacked_vec_env, make_stacked_vec_env
from sb3_pemaddpg.common.noise import AdaptiveGaussianNoise
from sb3_pemaddpg.common.runtime import (
    PRECISIONS,
    check_compiler,
    check_num_threads,
    cpu_training_settings,
    warn_without_fast_bf16,
)
from sb3_pemaddpg.common.warm_start import WarmStartMixin
from sb3_pemaddpg.pemaddpg.policies import (
    AttentionCentralCritic,
    AttentionPolicy,
    MlpCentralCritic,
    MlpPolicy,
    MultiAgentActor,
    MultiAgentPolicy,
)

SelfPEMADDPG = TypeVar("SelfPEMADDPG", bound="PEMADDPG")
SelfMADDPG = TypeVar("SelfMADDPG", bound="MADDPG")


def _stack_if_parallel_env(env: Any, pad_spaces: bool = False) -> Any:
    """
    A PettingZoo env (they have ``possible_agents``; gymnasium envs and VecEnvs do not) as a one-copy
    stacked VecEnv; anything else unchanged.

    :param env: the env passed by the user
    :param pad_spaces: pad agents' different spaces with SuperSuit
    :return: the stacked VecEnv, or ``env`` itself
    """
    if not hasattr(env, "possible_agents") or isinstance(env, VecEnv):
        return env
    return make_stacked_vec_env(lambda: env, pad_spaces=pad_spaces)


#: The prioritized buffer's keyword arguments that PE-MADDPG's own parameters set, and those parameters.
_PER_KWARGS = {"alpha": "per_alpha", "beta": "per_beta", "td_aggregation": "td_aggregation", "epsilon": "per_epsilon"}


def _replay_buffer_settings(
    prioritized_replay: bool,
    replay_buffer_class: type[MultiAgentReplayBuffer] | None,
    replay_buffer_kwargs: dict[str, Any] | None,
    per_alpha: float,
    per_beta: float,
    td_aggregation: str,
    per_epsilon: float,
) -> tuple[type[MultiAgentReplayBuffer], dict[str, Any]]:
    """
    The replay buffer class and its keyword arguments, the prioritized replay's set from the ``per_*``
    parameters; contradictions are refused rather than resolved one way silently.

    :return: the class and a new dict of keyword arguments
    """
    if replay_buffer_class is None:
        replay_buffer_class = PrioritizedMultiAgentReplayBuffer if prioritized_replay else MultiAgentReplayBuffer
    prioritized_class = issubclass(replay_buffer_class, PrioritizedMultiAgentReplayBuffer)
    if prioritized_class != prioritized_replay:
        raise ValueError(
            f"prioritized_replay={prioritized_replay} contradicts replay_buffer_class={replay_buffer_class.__name__}, "
            f"which is {'' if prioritized_class else 'not '}prioritized: pass prioritized_replay={prioritized_class}, "
            "or another buffer class."
        )
    kwargs = dict(replay_buffer_kwargs or {})
    given = [key for key in _PER_KWARGS if key in kwargs]
    if given and not prioritized_class:
        raise ValueError(f"replay_buffer_kwargs {given} are prioritized replay's; this buffer is uniform.")
    if prioritized_class:
        for key, value in zip(_PER_KWARGS, (per_alpha, per_beta, td_aggregation, per_epsilon)):
            if kwargs.setdefault(key, value) != value:
                raise ValueError(
                    f"replay_buffer_kwargs {key}={kwargs[key]!r} contradicts {_PER_KWARGS[key]}={value!r}: set it "
                    f"with the model's {_PER_KWARGS[key]} only."
                )
    return replay_buffer_class, kwargs


class PEMADDPG(WarmStartMixin, OffPolicyAlgorithm):
    """
    PE-MADDPG (Zhang, Wang and Ma, Electronics 15(8):1632, 2026): MADDPG under centralized training and
    decentralized execution, with three modules that can each be switched off:
    prioritized replay of joint transitions (priorities aggregated from the agents' TD errors),
    adaptive exploration noise (one Gaussian scale, raised after failed episodes and lowered after
    successful ones), and a multi-head attention centralized critic (``AttentionPolicy``).

    ``env`` is a PettingZoo ``ParallelEnv`` whose agents have ``Box`` spaces, or a VecEnv of stacked copies
    made by :func:`~sb3_pemaddpg.make_stacked_vec_env`. Actions are exchanged as ``(n_agents, act_dim)``
    arrays (or per-agent dicts in :meth:`predict`).

    :param policy: ``"AttentionPolicy"`` (default), ``"MlpPolicy"`` or a policy class; the env may also be
        passed in this position (``PEMADDPG(env)``)
    :param env: the environment to learn from (``None`` only when loading)
    :param learning_rate: the actors' learning rate, a float or a schedule of the progress remaining
    :param critic_learning_rate: the critics' learning rate, a float or a schedule
    :param buffer_size: the replay buffer's capacity in joint transitions
    :param learning_starts: how many steps of random actions to collect before learning (one batch)
    :param batch_size: the mini-batch size of each gradient step
    :param tau: the soft update coefficient of the target networks
    :param gamma: the discount factor. The failure penalty must outweigh the discounted per-step penalties
        (``max_step_penalty / (1 - gamma)``) or ending an episode early pays; mind it when raising gamma
    :param train_freq: update the model every ``train_freq`` steps (or ``(n, "episode")``)
    :param gradient_steps: gradient steps per update (``-1``: as many as env steps collected)
    :param prioritized_replay: use the prioritized multi-agent replay buffer
    :param per_alpha: prioritization exponent
    :param per_beta: initial importance-sampling exponent, annealed linearly to 1 over ``total_timesteps``
    :param td_aggregation: how agents' |TD errors| make one priority: "mean", "max", "sum" or "l2"
    :param per_epsilon: added to every priority
    :param adaptive_noise: adapt the exploration noise scale to episode outcomes (env's ``is_success``)
    :param noise_sigma: the (initial) Gaussian noise scale, in the normalized action space
    :param noise_sigma_min: the lower bound of the adaptive scale
    :param noise_sigma_max: the upper bound of the adaptive scale
    :param noise_sigma_step: how much one episode moves the scale
    :param noise_success_window: adapt on the success rate of this many recent episodes instead of each one
    :param noise_target_success_rate: with ``noise_success_window``, the success rate at or above which sigma
        falls (lower it for tasks whose success rate starts near zero)
    :param action_noise: an SB3 ``ActionNoise`` to use instead of the Gaussian noise above (then
        ``adaptive_noise`` must be ``False``)
    :param replay_buffer_class: a replay buffer class to use instead of the multi-agent ones
    :param replay_buffer_kwargs: keyword arguments of the replay buffer
    :param optimize_memory_usage: SB3's memory-efficient buffer (not with prioritized replay)
    :param pad_spaces: pad agents' different observation/action sizes with SuperSuit
    :param actor_preactivation_penalty: ``c`` of the actors' penalty ``c * sum_i mean(pre_i^2)`` on their
        pre-Tanh outputs (openai/maddpg uses 1e-3): without it a saturated actor (Tanh' ~ 0) cannot move
        off the bound of its action range. 0 turns it off
    :param max_grad_norm: clip the critics' and the actors' gradient norms (each network as a whole) to
        this value; ``None``: no clipping
    :param twin_critics: TD3's three changes, made multi-agent (MATD3, Ackermann et al. 2019): twin critics per
        agent (the TD target takes the smaller value), delayed actor updates (``policy_delay`` 2) and target
        policy smoothing (``target_policy_noise`` 0.2)
    :param policy_delay: update the actors and the target networks once every ``policy_delay`` critic updates;
        ``None``: 2 with ``twin_critics``, else 1 (every update)
    :param target_policy_noise: the std of TD3's target policy smoothing: Gaussian noise added to every
        agent's target action (in the normalized action space, clipped to ``[-1, 1]`` after), 0 turns it off;
        ``None``: 0.2 with ``twin_critics``, else 0
    :param target_noise_clip: the smoothing noise is clipped to ``[-target_noise_clip, target_noise_clip]``
    :param flush_denormal: flush denormal floats to zero during ``learn()`` (see
        :func:`~sb3_pemaddpg.common.runtime.flush_denormals`: Adam's moments of weights with zero gradients decay
        into the slow subnormal range); the caller's mode is restored afterwards
    :param num_threads: torch's intra-op threads during ``learn()`` on the CPU, the caller's count restored
        afterwards. ``None``: one thread, the fastest for these small networks and the only one that is
        not slowed down many times by other processes on the cores, unless the caller chose a count with
        ``torch.set_num_threads`` (or ``OMP_NUM_THREADS``), which is kept (see
        :func:`~sb3_pemaddpg.common.runtime.resolve_num_threads`). Not used on a GPU
    :param precision: ``"fp32"``, or ``"bf16"`` for bf16 autocast of the update (each critic head's last
        layer, the TD targets and errors, the priorities, IS weights, losses' reductions, optimizer state
        and soft updates stay fp32); warns where the device has no fast bf16 path
    :param compile_losses: ``torch.compile`` the critic and actor losses (a cold compile takes minutes; needs
        a C++ compiler on the CPU). The compiled critic loss draws the target policy smoothing noise from
        inductor's generator, so a compiled run is not bit-identical to an eager run of the same seed
    :param n_episodes: the episode budget of ``learn()`` called without ``total_timesteps`` (the paper: 500)
    :param policy_kwargs: keyword arguments of the policy (``net_arch``, ``embed_dim``, ``n_heads``,
        ``share_actor_parameters``, ``share_critic_heads``, ``weights_init_std``, ...)
    :param stats_window_size: window of the rollout statistics
    :param tensorboard_log: the TensorBoard log folder (``None``: no TensorBoard)
    :param verbose: 0 none, 1 info, 2 debug
    :param seed: the random seed
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the networks at creation (SB3's ``load`` passes ``False``)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "AttentionPolicy": AttentionPolicy,
        "MlpPolicy": MlpPolicy,
    }
    policy: MultiAgentPolicy
    default_policy: ClassVar[str] = "AttentionPolicy"
    observation_space: spaces.Box
    action_space: spaces.Box
    replay_buffer: MultiAgentReplayBuffer
    # The policy's networks, aliased by `_create_aliases` (as SB3's TD3 does).
    actor: MultiAgentActor
    actor_target: MultiAgentActor
    critic: MlpCentralCritic | AttentionCentralCritic
    critic_target: MlpCentralCritic | AttentionCentralCritic
    critic_twin: MlpCentralCritic | AttentionCentralCritic | None
    critic_twin_target: MlpCentralCritic | AttentionCentralCritic | None

    def __init__(
        self,
        policy: str | type[MultiAgentPolicy] | GymEnv | Any = None,
        env: GymEnv | Any = None,
        learning_rate: float | Schedule = 1e-4,
        critic_learning_rate: float | Schedule = 2e-4,
        buffer_size: int = 20_000,
        learning_starts: int = 128,
        batch_size: int = 128,
        tau: float = 0.005,
        gamma: float = 0.95,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        prioritized_replay: bool = True,
        per_alpha: float = 0.6,
        per_beta: float = 0.4,
        td_aggregation: str = "mean",
        per_epsilon: float = 1e-6,
        adaptive_noise: bool = True,
        noise_sigma: float = 0.2,
        noise_sigma_min: float = 0.02,
        noise_sigma_max: float = 0.5,
        noise_sigma_step: float = 0.02,
        noise_success_window: int | None = None,
        noise_target_success_rate: float = 0.5,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[MultiAgentReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        pad_spaces: bool = False,
        actor_preactivation_penalty: float = 1e-3,
        max_grad_norm: float | None = None,
        twin_critics: bool = False,
        policy_delay: int | None = None,
        target_policy_noise: float | None = None,
        target_noise_clip: float = 0.5,
        flush_denormal: bool = True,
        num_threads: int | None = None,
        precision: str = "fp32",
        compile_losses: bool = False,
        n_episodes: int = 500,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        # `PEMADDPG(env)`: the env came in the policy's position.
        if policy is not None and not isinstance(policy, str) and not isinstance(policy, type):
            if env is not None:
                raise TypeError("Got an env both as `policy` and as `env`; pass `PEMADDPG(policy, env)`.")
            policy, env = None, policy
        if policy is None:
            policy = self.default_policy
        env = _stack_if_parallel_env(env, pad_spaces)
        # A copy: the critic's schedule is added to it in `_setup_model`, the caller's dict stays as it was.
        policy_kwargs = dict(policy_kwargs or {})
        n_critics = 2 if twin_critics else 1
        if policy_kwargs.setdefault("n_critics", n_critics) != n_critics:
            raise ValueError(
                f"policy_kwargs n_critics={policy_kwargs['n_critics']} contradicts twin_critics={twin_critics}: twin "
                "critics are one setting; pass twin_critics=True (or False) and drop n_critics from policy_kwargs."
            )
        if policy_delay is None:
            policy_delay = 2 if twin_critics else 1
        if target_policy_noise is None:
            target_policy_noise = 0.2 if twin_critics else 0.0
        if prioritized_replay and optimize_memory_usage:
            raise ValueError(
                "optimize_memory_usage=True cannot be combined with prioritized_replay=True (the memory-efficient "
                "buffer shares rows between transitions). Turn one of them off."
            )
        if action_noise is not None and adaptive_noise:
            raise ValueError(
                "An SB3 `action_noise` replaces the adaptive Gaussian noise; pass adaptive_noise=False with it."
            )
        if not 0 <= per_beta <= 1:
            raise ValueError(f"per_beta must lie in [0, 1], got {per_beta}.")
        if n_episodes < 1:
            raise ValueError(f"n_episodes must be >= 1, got {n_episodes}.")
        if actor_preactivation_penalty < 0:
            raise ValueError(f"actor_preactivation_penalty must be >= 0, got {actor_preactivation_penalty}.")
        if max_grad_norm is not None and not max_grad_norm > 0:
            raise ValueError(f"max_grad_norm must be > 0 or None, got {max_grad_norm}.")
        if policy_delay < 1:
            raise ValueError(f"policy_delay must be >= 1, got {policy_delay}.")
        if target_policy_noise < 0 or target_noise_clip <= 0:
            raise ValueError(
                f"target_policy_noise must be >= 0 and target_noise_clip > 0, got {target_policy_noise} and "
                f"{target_noise_clip}."
            )
        check_num_threads(num_threads)
        if precision not in PRECISIONS:
            raise ValueError(f"Unknown precision {precision!r}; choose one of {PRECISIONS}.")
        replay_buffer_class, replay_buffer_kwargs = _replay_buffer_settings(
            prioritized_replay,
            replay_buffer_class,
            replay_buffer_kwargs,
            per_alpha,
            per_beta,
            td_aggregation,
            per_epsilon,
        )
        super().__init__(
            policy,
            env,
            learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            sde_support=False,
            support_multi_env=True,
            supported_action_spaces=(spaces.Box,),
        )
        self.critic_learning_rate = critic_learning_rate
        self.prioritized_replay = prioritized_replay
        self.twin_critics = twin_critics
        self.per_beta = per_beta
        self.n_episodes = n_episodes
        self.actor_preactivation_penalty = actor_preactivation_penalty
        self.max_grad_norm = max_grad_norm
        self.policy_delay = policy_delay
        self.target_policy_noise, self.target_noise_clip = target_policy_noise, target_noise_clip
        self.flush_denormal = flush_denormal
        self.num_threads = num_threads
        self.precision, self.compile_losses = precision, compile_losses
        self.adaptive_noise = adaptive_noise
        self.exploration_noise: AdaptiveGaussianNoise | None = None
        if action_noise is None:
            self.exploration_noise = AdaptiveGaussianNoise(
                noise_sigma,
                noise_sigma_min,
                noise_sigma_max,
                noise_sigma_step,
                adaptive_noise,
                noise_success_window,
                noise_target_success_rate,
            )
        self._warned_no_success = False
        self._init_warm_start()
        self.agent_ids: list[str] = []
        if self.env is not None:
            self._check_env(self.env)
        if precision == "bf16":
            warn_without_fast_bf16(self.device)
        if compile_losses:
            check_compiler(self.device)
        if _init_setup_model:
            self._setup_model()

    @staticmethod
    def _wrap_env(env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        return OffPolicyAlgorithm._wrap_env(_stack_if_parallel_env(env), verbose, monitor_wrapper)

    def _check_env(self, env: VecEnv) -> None:
        if not is_stacked_vec_env(env):
            raise ValueError(
                f"PE-MADDPG needs a PettingZoo ParallelEnv or a stacked VecEnv with observation space "
                f"Box(n_agents, obs_dim) and action space Box(n_agents, act_dim); got {env.observation_space} and "
                f"{env.action_space}. Build one with sb3_pemaddpg.make_stacked_vec_env(env_fn, n_envs)."
            )
        assert isinstance(env.observation_space, spaces.Box) and isinstance(env.action_space, spaces.Box)
        if self._vec_normalize_env is not None and self._vec_normalize_env.norm_reward:
            raise ValueError(
                "VecNormalize(norm_reward=True) is not supported: it would normalize only the team reward, not the "
                "per-agent rewards the critics learn. Use VecNormalize(env, norm_reward=False)."
            )
        try:
            self.agent_ids = list(env.get_attr("possible_agents")[0])
        except AttributeError:
            self.agent_ids = [f"agent_{i}" for i in range(env.action_space.shape[0])]
        n_agents, obs_dim = env.observation_space.shape
        act_dim = env.action_space.shape[1]
        try:  # the agents' own sizes, which differ from the stacked ones when the adapter pads (pad_spaces=True)
            self.agent_observation_sizes = dict(env.get_attr("agent_observation_sizes")[0])
            self.agent_action_sizes = dict(env.get_attr("agent_action_sizes")[0])
        except AttributeError:
            self.agent_observation_sizes = dict.fromkeys(self.agent_ids, obs_dim)
            self.agent_action_sizes = dict.fromkeys(self.agent_ids, act_dim)

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        super().set_env(self._wrap_env(env, self.verbose), force_reset=force_reset)
        assert self.env is not None  # set by `set_env` above
        self._check_env(self.env)

    def _setup_model(self) -> None:
        self.critic_lr_schedule = FloatSchedule(self.critic_learning_rate)
        self.policy_kwargs["critic_lr_schedule"] = self.critic_lr_schedule
        super()._setup_model()
        self._create_aliases()
        self._critic_loss_fn, self._actor_loss_fn = self._critic_loss, self._actor_loss
        if self.compile_losses:
            self._critic_loss_fn, self._actor_loss_fn = th.compile(self._critic_loss), th.compile(self._actor_loss)

    def _create_aliases(self) -> None:
        self.actor = self.policy.actor
        self.actor_target = self.policy.actor_target
        self.critic = self.policy.critic
        self.critic_target = self.policy.critic_target
        self.critic_twin, self.critic_twin_target = self.policy.critic_twin, self.policy.critic_twin_target

    @property
    def n_agents(self) -> int:
        return self.action_space.shape[0]

    def _critic_loss(self, data: MultiAgentReplayBufferSamples) -> tuple[th.Tensor, th.Tensor]:
        """
        The critics' importance-weighted TD loss, with per-agent targets
        ``y_i = r_i + gamma (1 - done) Q'_i(o', mu'(o'))`` from the target networks. With twin critics
        (MATD3) ``Q'_i`` is the smaller of the two target critics' values, both critics regress onto the same
        ``y_i`` and their losses add up; with ``target_policy_noise`` every agent's target action is smoothed.

        :param data: a mini-batch of joint transitions
        :return: the loss (a scalar: the sum over agents (and critics) of each agent's weighted mean squared TD
            error, so every head gets its own gradient) and the detached TD errors, shape
            ``(batch, n_agents)``; with twin critics the mean of the two critics' absolute TD errors (the
            priorities)
        """
        # With precision="bf16" the matmuls run in bf16; the critics' last layers give fp32 Q values, so
        # target_q, the TD errors (the priorities), the IS weights and the reductions stay fp32.
        with self._autocast():
            with th.no_grad():
                next_actions = self.actor_target(data.next_observations)
                if self.target_policy_noise > 0:
                    # th.randn, not randn_like: the actions are a transposed view, randn_like would lay the
                    # draws out in its stride order.
                    noise = th.randn(next_actions.shape, device=next_actions.device) * self.target_policy_noise
                    noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
                    next_actions = (next_actions + noise).clamp(-1.0, 1.0)
                next_q = self.critic_target(data.next_observations, next_actions).float()
                if self.critic_twin_target is not None:
                    twin_q = self.critic_twin_target(data.next_observations, next_actions).float()
                    next_q = th.minimum(next_q, twin_q)
                target_q = data.rewards + self.gamma * (1.0 - data.dones) * next_q
            td_errors = self.critic(data.observations, data.actions).float() - target_q
            loss = (data.weights * td_errors.pow(2)).mean(dim=0).sum()
            if self.critic_twin is not None:
                twin_td_errors = self.critic_twin(data.observations, data.actions).float() - target_q
                loss = loss + (data.weights * twin_td_errors.pow(2)).mean(dim=0).sum()
                td_errors = (td_errors.abs() + twin_td_errors.abs()) / 2
        return loss, td_errors.detach()

    def _actor_loss(
        self,
        data: MultiAgentReplayBufferSamples,
        demo: MultiAgentReplayBufferSamples | None = None,
        anchor_weight: th.Tensor | None = None,
    ) -> th.Tensor:
        """
        Every actor's deterministic policy gradient loss: ``-Q_i`` with agent i's action replaced by
        ``mu_i(o_i)`` and the other agents' actions kept from the buffer, plus the pre-activation penalty
        ``c * sum_i mean(pre_i^2)`` that keeps the Tanh outputs off their flat ends; with a demonstration
        batch, TD3+BC's anchor ``-lambda_i Q_i + w * mean (mu_i(o_i) - a_i)^2``.

        :param data: a mini-batch of joint transitions
        :param demo: a mini-batch of demonstrations (``None``: no anchor)
        :param anchor_weight: the anchor's weight ``w``, a 0-d tensor (a tensor, so that a compiled loss is
            not recompiled as it decays)
        :return: the loss, a scalar (summed over agents)
        """
        with self._autocast():
            pre_activation = self.actor.pre_activation(data.observations).float()
            q = self.critic.q_with_own_actions(data.observations, data.actions, th.tanh(pre_activation)).float()
            if demo is not None:
                # lambda_i = alpha / mean|Q_i| (detached) makes the Q term scale-free, so the cloning term
                # keeps the same pull whatever the size of the returns.
                lambdas = self.anchor_alpha / q.abs().mean(dim=0).detach().clamp_min(1e-6)
                cloning = (self.actor(demo.observations).float() - demo.actions).pow(2).mean(dim=(0, 2))
                loss = -(lambdas * q.mean(dim=0)).sum() + anchor_weight * cloning.sum()
            else:
                loss = -q.mean(dim=0).sum()
        if self.actor_preactivation_penalty > 0:
            loss = loss + self.actor_preactivation_penalty * pre_activation.pow(2).mean(dim=(0, 2)).sum()
        return loss

    def _autocast(self) -> th.autocast:
        """bf16 autocast of the update's matmuls with ``precision="bf16"``; a no-op context otherwise."""
        return th.autocast(self.device.type, dtype=th.bfloat16, enabled=self.precision == "bf16")

    def _step(self, loss: th.Tensor, optimizer: th.optim.Optimizer, params: list[th.nn.Parameter]) -> None:
        """
        One optimizer step on ``loss``'s gradient with respect to ``params`` only.

        The gradient buffers are kept and overwritten (``set_to_none=False``, ``backward(inputs=...)``)
        rather than allocated anew each step: fewer allocations per update.
        """
        optimizer.zero_grad(set_to_none=False)
        loss.backward(inputs=params)
        if self.max_grad_norm is not None:
            th.nn.utils.clip_grad_norm_(params, self.max_grad_norm)
        optimizer.step()

    def train(self, gradient_steps: int, batch_size: int = 128) -> None:
        """
        Algorithm 1's update, ``gradient_steps`` times: sample (prioritized) joint transitions; one step of
        the critics on :meth:`_critic_loss`, one of the actors on :meth:`_actor_loss` and soft target updates
        (every ``policy_delay``-th update); new priorities from the per-agent TD errors.
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.actor.optimizer)
        critic_lr = self.critic_lr_schedule(self._current_progress_remaining)
        update_learning_rate(self.critic.optimizer, critic_lr)
        self.logger.record("train/critic_learning_rate", critic_lr)
        per_buffer = self.replay_buffer if isinstance(self.replay_buffer, PrioritizedMultiAgentReplayBuffer) else None
        if per_buffer is not None:
            per_buffer.beta = self.per_beta + (1.0 - self.per_beta) * (1.0 - self._current_progress_remaining)
        actor_params, critic_params = list(self.actor.parameters()), self.policy.critic_parameters()
        critic_losses, actor_losses = [], []
        for step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            critic_loss, td_errors = self._critic_loss_fn(data)
            self._step(critic_loss, self.critic.optimizer, critic_params)
            # TD3's delayed updates count from 1, as SB3's TD3 does (policy_delay=1: every update).
            if (self._n_updates + step + 1) % self.policy_delay == 0:
                anchor_weight = self._anchor_weight()
                if anchor_weight > 0:
                    demo = self._anchor_batch(data, batch_size)
                    weight = th.tensor(anchor_weight, device=self.device)
                    actor_loss = self._actor_loss_fn(data, demo, weight)
                else:
                    actor_loss = self._actor_loss_fn(data)
                self._step(actor_loss, self.actor.optimizer, actor_params)
                self.policy.soft_update_targets(self.tau)
                actor_losses.append(actor_loss.item() / self.n_agents)
            if per_buffer is not None:
                per_buffer.update_priorities(data.indices, td_errors)
            critic_losses.append(critic_loss.item() / self.n_agents / self.policy.n_critics)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/critic_loss", float(np.mean(critic_losses)))
        if actor_losses:
            self.logger.record("train/actor_loss", float(np.mean(actor_losses)))
        if self.exploration_noise is not None:
            self.logger.record("train/noise_sigma", self.exploration_noise.sigma)
        if per_buffer is not None:
            self.logger.record("train/per_beta", per_buffer.beta)
            self.logger.record("train/per_weight_mean", data.weights.mean().item())
            self.logger.record("train/per_weight_min", data.weights.min().item())
            self.logger.record("train/per_priority_max", per_buffer.max_priority)
            self.logger.record("train/per_priority_total", per_buffer.tree.total)

    def _sample_action(
        self, learning_starts: int, action_noise: ActionNoise | None = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        if self.num_timesteps < learning_starts:
            unscaled_action = np.array([self.action_space.sample() for _ in range(n_envs)])
            scaled_action = self.policy.scale_action(unscaled_action)
        else:
            # The actors directly (SB3's `predict` unscales what is scaled again here): `_last_obs` is the
            # stacked VecEnv's (n_envs, n_agents, obs_dim) batch, already normalized by any VecNormalize.
            with th.inference_mode():
                obs = th.as_tensor(self._last_obs, device=self.device, dtype=th.float32)
                scaled_action = self.actor(obs).cpu().numpy()
            if self.exploration_noise is not None:
                scaled_action = np.clip(scaled_action + self.exploration_noise(scaled_action.shape), -1, 1)
            elif action_noise is not None:
                scaled_action = np.clip(scaled_action + action_noise(), -1, 1)
        return self.policy.unscale_action(scaled_action), scaled_action

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        super()._update_info_buffer(infos, dones)
        # Only training rollouts reach this method (evaluation uses its own env and `predict`), so only
        # training episodes adapt the noise; the random warm-up's episodes say nothing of the actors.
        if dones is None or self.exploration_noise is None or not self.exploration_noise.adaptive:
            return
        if self.num_timesteps < self.learning_starts:
            return
        for info, done in zip(infos, dones):
            if not done:
                continue
            success = info.get("is_success")
            if success is None:
                if not self._warned_no_success:
                    warnings.warn(
                        "The env reports no `is_success` in its last-step info: the adaptive noise keeps "
                        f"sigma fixed at {self.exploration_noise.sigma}.",
                        stacklevel=2,
                    )
                    self._warned_no_success = True
                continue
            self.exploration_noise.update(bool(success))

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray | dict[str, np.ndarray], tuple[np.ndarray, ...] | None]:
        """
        The agents' actions (the actors are deterministic; exploration noise is added only in training).

        :param observation: stacked ``(n_agents, obs_dim)`` or ``(n_envs, n_agents, obs_dim)``, or a dict
            agent -> ``(obs_dim,)`` / ``(n_envs, obs_dim)`` as PettingZoo returns it
        :param state: unused (no recurrence)
        :param episode_start: unused
        :param deterministic: unused
        :return: actions in the env's bounds, of the same form as ``observation``, and ``None``
        """
        if not isinstance(observation, dict):
            return super().predict(observation, state, episode_start, deterministic)
        if set(observation) != set(self.agent_ids):
            raise ValueError(
                f"The observation dict has agents {sorted(observation)}, the model was built for {self.agent_ids}."
            )
        stacked = np.stack([self._padded_observation(agent, observation[agent]) for agent in self.agent_ids], axis=-2)
        actions, state = super().predict(stacked, state, episode_start, deterministic)
        # Each agent's action in its own space (padded models drop the padding's extra components).
        sizes = getattr(self, "agent_action_sizes", {})
        return {agent: actions[..., i, : sizes.get(agent)] for i, agent in enumerate(self.agent_ids)}, state

    def _padded_observation(self, agent: str, observation: np.ndarray) -> np.ndarray:
        """One agent's observation ``(..., own_dim)`` zero-padded to the stacked width, as SuperSuit pads it."""
        observation = np.asarray(observation)
        width = self.observation_space.shape[-1]
        own = getattr(self, "agent_observation_sizes", {}).get(agent, width)
        if observation.shape[-1:] not in ((own,), (width,)):
            raise ValueError(
                f"Agent {agent!r}'s observation has shape {observation.shape}; the model expects (..., {own})."
            )
        if observation.shape[-1] == width:
            return observation
        padding = [(0, 0)] * (observation.ndim - 1) + [(0, width - own)]
        return np.pad(observation, padding)

    def _default_total_timesteps(self) -> int:
        assert self.env is not None
        lengths = self.env.get_attr("max_episode_steps")
        if not lengths or lengths[0] is None:
            raise ValueError(
                "learn() without total_timesteps trains n_episodes episodes, which needs the env's episode length "
                "(`max_steps` or `max_cycles`); this env has none. Pass total_timesteps."
            )
        # Enough steps for every copy to play its share of the episodes at full length.
        rounds = -(-self.n_episodes // self.n_envs)
        return int(rounds * self.n_envs * lengths[0])

    def learn(
        self: SelfPEMADDPG,
        total_timesteps: int | None = None,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "PEMADDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfPEMADDPG:
        """
        Train the model.

        With ``total_timesteps=None`` this is the paper's protocol: ``n_episodes`` (500) episodes in total
        over all env copies, with ``total_timesteps = n_episodes x max_steps`` (rounded up to whole rounds
        of the env copies) for the learning-rate schedules and the annealing of the PER ``beta``; episodes
        that end early leave part of that budget unused, so beta may stop short of 1.

        :param total_timesteps: the number of env steps (over all copies); ``None`` for the episode budget
        :param callback: SB3 callback(s) called at every step
        :param log_interval: log every ``log_interval`` episodes
        :param tb_log_name: the TensorBoard run name
        :param reset_num_timesteps: restart the step counter (``False`` to continue a training)
        :param progress_bar: show a progress bar (needs tqdm and rich)
        :return: the trained model
        """
        if total_timesteps is None:
            # Continuing (reset_num_timesteps=False): only what is left of the episode budget.
            done_steps, done_episodes = (0, 0) if reset_num_timesteps else (self.num_timesteps, self._episode_num)
            if done_episodes >= self.n_episodes:
                raise ValueError(f"The episode budget ({self.n_episodes} episodes) is already spent.")
            total_timesteps = max(self._default_total_timesteps() - done_steps, 1)
            stop = StopTrainingOnTotalEpisodes(self.n_episodes - done_episodes, verbose=self.verbose)
            if callback is None:
                callback = stop
            elif isinstance(callback, list):
                callback = CallbackList([*callback, stop])
            else:
                # A plain callable becomes SB3's ConvertCallback, as `learn` itself would make it.
                callback = CallbackList(
                    [callback if isinstance(callback, BaseCallback) else ConvertCallback(callback), stop]
                )
        with cpu_training_settings(self.device, self.num_threads, self.flush_denormal):
            return super().learn(
                total_timesteps=total_timesteps,
                callback=callback,
                log_interval=log_interval,
                tb_log_name=tb_log_name,
                reset_num_timesteps=reset_num_timesteps,
                progress_bar=progress_bar,
            )

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "actor",
            "critic",
            "actor_target",
            "critic_target",
            "critic_twin",
            "critic_twin_target",
            "_critic_loss_fn",
            "_actor_loss_fn",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "actor.optimizer", "critic.optimizer"], []


class MADDPG(PEMADDPG):
    """
    MADDPG (Lowe et al., 2017), the paper's baseline: PE-MADDPG with its three modules off (uniform
    replay, fixed Gaussian noise of scale ``noise_sigma`` = 0.2, ``MlpPolicy`` critics on the joint
    observations and actions). Each module can be switched back on for the ablation variants, e.g.
    ``MADDPG(env, prioritized_replay=True)`` (+PER) or ``MADDPG("AttentionPolicy", env)`` (+attention).
    Takes the same parameters as :class:`PEMADDPG` (only these two defaults and the policy's differ).
    """

    default_policy: ClassVar[str] = "MlpPolicy"

    def __init__(
        self,
        policy: str | type[MultiAgentPolicy] | GymEnv | Any = None,
        env: GymEnv | Any = None,
        learning_rate: float | Schedule = 1e-4,
        critic_learning_rate: float | Schedule = 2e-4,
        buffer_size: int = 20_000,
        learning_starts: int = 128,
        batch_size: int = 128,
        tau: float = 0.005,
        gamma: float = 0.95,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        prioritized_replay: bool = False,
        per_alpha: float = 0.6,
        per_beta: float = 0.4,
        td_aggregation: str = "mean",
        per_epsilon: float = 1e-6,
        adaptive_noise: bool = False,
        noise_sigma: float = 0.2,
        noise_sigma_min: float = 0.02,
        noise_sigma_max: float = 0.5,
        noise_sigma_step: float = 0.02,
        noise_success_window: int | None = None,
        noise_target_success_rate: float = 0.5,
        action_noise: ActionNoise | None = None,
        replay_buffer_class: type[MultiAgentReplayBuffer] | None = None,
        replay_buffer_kwargs: dict[str, Any] | None = None,
        optimize_memory_usage: bool = False,
        pad_spaces: bool = False,
        actor_preactivation_penalty: float = 1e-3,
        max_grad_norm: float | None = None,
        twin_critics: bool = False,
        policy_delay: int | None = None,
        target_policy_noise: float | None = None,
        target_noise_clip: float = 0.5,
        flush_denormal: bool = True,
        num_threads: int | None = None,
        precision: str = "fp32",
        compile_losses: bool = False,
        n_episodes: int = 500,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        super().__init__(
            policy=policy,
            env=env,
            learning_rate=learning_rate,
            critic_learning_rate=critic_learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            prioritized_replay=prioritized_replay,
            per_alpha=per_alpha,
            per_beta=per_beta,
            td_aggregation=td_aggregation,
            per_epsilon=per_epsilon,
            adaptive_noise=adaptive_noise,
            noise_sigma=noise_sigma,
            noise_sigma_min=noise_sigma_min,
            noise_sigma_max=noise_sigma_max,
            noise_sigma_step=noise_sigma_step,
            noise_success_window=noise_success_window,
            noise_target_success_rate=noise_target_success_rate,
            action_noise=action_noise,
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            optimize_memory_usage=optimize_memory_usage,
            pad_spaces=pad_spaces,
            actor_preactivation_penalty=actor_preactivation_penalty,
            max_grad_norm=max_grad_norm,
            twin_critics=twin_critics,
            policy_delay=policy_delay,
            target_policy_noise=target_policy_noise,
            target_noise_clip=target_noise_clip,
            flush_denormal=flush_denormal,
            num_threads=num_threads,
            precision=precision,
            compile_losses=compile_losses,
            n_episodes=n_episodes,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )

    def learn(
        self: SelfMADDPG,
        total_timesteps: int | None = None,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "MADDPG",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfMADDPG:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
