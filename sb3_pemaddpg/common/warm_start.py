"""Warm starts from demonstrations: behaviour cloning, a critic warm-up and the TD3+BC anchor of the actor loss."""

from __future__ import annotations

import io
import pathlib
from collections.abc import Mapping
from typing import Any, TypeVar, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl

from sb3_pemaddpg.common.buffers import MultiAgentReplayBuffer, MultiAgentReplayBufferSamples
from sb3_pemaddpg.common.demonstrations import (
    Demonstrator,
    collect_demonstrations,
    copy_demonstrations,
    dataset_to_buffer,
    demonstrator_actions,
    scale_actions,
)

SelfWarmStart = TypeVar("SelfWarmStart", bound="WarmStartMixin")

#: The demonstration buffer's file beside a replay buffer file ``<stem>.pkl``: ``<stem>_demonstrations.pkl``.
DEMONSTRATIONS_SUFFIX = "_demonstrations.pkl"


def demonstrations_path(replay_buffer_path: str | pathlib.Path) -> pathlib.Path:
    """
    Where :meth:`WarmStartMixin.save_replay_buffer` puts the demonstration buffer: beside the replay buffer.

    :param replay_buffer_path: the replay buffer's file, with or without the ``.pkl`` that SB3 adds
    :return: ``<folder>/<stem>_demonstrations.pkl``
    """
    path = pathlib.Path(replay_buffer_path)
    return path.with_name(path.stem + DEMONSTRATIONS_SUFFIX)


class WarmStartMixin(OffPolicyAlgorithm):
    """
    Warm starts of a multi-agent actor-critic (beyond the paper; what a robotics user would do): record a
    demonstrator's joint transitions into a demonstration buffer that is never overwritten, clone every actor
    from them, warm the critics up on them (the actors fixed), then train with an anchor term per agent in the
    actor loss, ``-lambda_i Q_i + w * mean (mu_i(o_i) - a_i)^2`` on a demonstration batch,
    ``lambda_i = alpha / mean|Q_i|`` (TD3+BC).

    The algorithm provides ``actor``, ``actor_target``, ``critic``, ``policy`` (with ``critic_parameters()`` and
    ``soft_update_targets(tau, critics_only)``), ``_critic_loss(batch)`` and ``_step(loss, optimizer, params)``;
    its actor loss reads :meth:`_anchor_weight` and :meth:`_anchor_batch`.

    The anchor's state (``anchor_active``, ``anchor_alpha``, ``anchor_decay_steps``, ``query_demonstrator``, the
    update count at the warm start) is saved with the model; the demonstration buffer is saved beside the replay
    buffer (:meth:`save_replay_buffer`). A loaded model whose anchor is still on and cannot find its
    demonstrations (or, with ``query_demonstrator``, its demonstrator) refuses to train rather than drop it.

    Observations: the demonstration buffer stores raw observations, as SB3's replay buffer does, and is sampled
    through the model's ``VecNormalize`` (if any); demonstrators always see raw observations.
    """

    demonstration_buffer: MultiAgentReplayBuffer | None
    anchor_demonstrator: Demonstrator | None
    anchor_active: bool
    anchor_alpha: float
    anchor_decay_steps: int | None
    query_demonstrator: bool
    _warm_start_updates: int
    replay_buffer: MultiAgentReplayBuffer
    action_space: spaces.Box
    # Provided by the algorithm (see the class docstring).
    policy: Any
    actor: Any
    actor_target: Any
    critic: Any

    def _init_warm_start(self) -> None:
        """The anchor's state before any warm start: off."""
        self.demonstration_buffer = None
        self.anchor_active = False
        self.anchor_alpha, self.anchor_decay_steps = 2.5, None
        # With warm_start(anchor_demonstrator=...): it labels the anchor's replay batches. Not saved (any
        # callable); after `load`, set it again before training.
        self.query_demonstrator = False
        self.anchor_demonstrator = None
        self._warm_start_updates = 0

    def _critic_loss(self, data: MultiAgentReplayBufferSamples) -> tuple[th.Tensor, th.Tensor]:
        raise NotImplementedError

    def _step(self, loss: th.Tensor, optimizer: th.optim.Optimizer, params: list[th.nn.Parameter]) -> None:
        raise NotImplementedError

    def warm_start(
        self: SelfWarmStart,
        demonstrations: Demonstrator | Mapping[str, np.ndarray] | MultiAgentReplayBuffer,
        n_transitions: int = 10_000,
        bc_steps: int = 5_000,
        bc_learning_rate: float = 1e-3,
        critic_warmup_steps: int = 5_000,
        anchor_alpha: float = 2.5,
        anchor_decay_steps: int | None = None,
        copy_to_replay: bool = True,
        anchor_demonstrator: Demonstrator | None = None,
        seed: int | None = None,
        demonstration_noise: float = 0.0,
    ) -> SelfWarmStart:
        """
        Start from a demonstrator: record its joint transitions, clone every actor from them, warm the critics
        up on them (the actors fixed), then train with the anchor. Without the critic warm-up, the untrained
        critic's gradient pulls a cloned actor off within ~10 updates. Call it before ``learn()``; the random
        warm-up (``learning_starts``) is then skipped, since the actors already act. MADDPG and PE-MADDPG
        warm-start identically.

        When the anchor's weight ``w`` has decayed to 0 the actor loss is the plain ``-Q_i``: its Q term jumps
        from ``-lambda_i Q_i`` to ``-Q_i`` (``lambda_i = alpha / mean|Q_i|``, which is not 1 in general), so the
        actors' step size changes at that update.

        :param demonstrations: a demonstrator (callable ``obs (n_envs, n_agents, obs_dim) -> actions`` in the
            env's units, or an object with SB3's ``predict``) flown in this model's env, seeing raw
            observations; a dataset of joint transitions with raw observations (see
            :func:`~sb3_pemaddpg.common.demonstrations.dataset_to_buffer`); or a filled
            :class:`~sb3_pemaddpg.common.buffers.MultiAgentReplayBuffer` of raw observations
        :param n_transitions: the transitions to record from a demonstrator
        :param bc_steps: behaviour-cloning gradient steps of the actors (mean squared action error)
        :param bc_learning_rate: their learning rate (a separate Adam; the actors' optimizer starts fresh)
        :param critic_warmup_steps: TD steps of the critics on the demonstrations before any actor update
        :param anchor_alpha: ``alpha`` of the anchor (TD3+BC's 2.5)
        :param anchor_decay_steps: the anchor's weight ``w`` falls linearly from 1 to 0 over this many updates
            after the warm start; ``None``: ``w`` stays 1
        :param copy_to_replay: also add the demonstrations to the replay buffer (there they age out like any
            transition; the demonstration buffer keeps them all). With ``n_envs`` env copies they fill whole
            rows of ``n_envs`` transitions, the last row completed with the first demonstrations again
        :param anchor_demonstrator: a demonstrator (as above) to query in the anchor: after the warm start its
            batch is the update's replay batch labelled with this demonstrator's actions on those (raw)
            observations (expert queries, as in DAgger) instead of recorded demonstrations, so the anchor also
            holds on the states the learned actors reach, which recorded demonstrations do not cover. ``None``:
            recorded demonstrations. It is not saved with the model (any callable): after ``load``, set
            ``model.anchor_demonstrator`` again before training, or training refuses to start
        :param seed: seed of the env's first reset while recording
        :param demonstration_noise: std of the Gaussian noise on the demonstrator's normalized actions while
            recording, the noisy actions executed and stored (DART); ``0``: its own actions. See
            :func:`~sb3_pemaddpg.common.demonstrations.collect_demonstrations`
        :return: the warm-started model
        """
        for name, value in (("bc_steps", bc_steps), ("critic_warmup_steps", critic_warmup_steps)):
            if value < 0:
                raise ValueError(f"{name} must be >= 0, got {value}.")
        if anchor_alpha <= 0:
            raise ValueError(f"anchor_alpha must be > 0, got {anchor_alpha}.")
        if anchor_decay_steps is not None and anchor_decay_steps < 1:
            raise ValueError(f"anchor_decay_steps must be >= 1 or None, got {anchor_decay_steps}.")
        if self.env is None:
            raise ValueError("warm_start needs the model's env; pass env when creating or loading the model.")
        if anchor_demonstrator is not None and not (
            callable(anchor_demonstrator) or hasattr(anchor_demonstrator, "predict")
        ):
            raise TypeError(
                "anchor_demonstrator must be callable (obs -> joint actions) or have predict(obs); got "
                f"{type(anchor_demonstrator)}."
            )
        recorded = isinstance(demonstrations, (MultiAgentReplayBuffer, Mapping))
        if demonstration_noise and recorded:
            raise ValueError(
                "demonstration_noise perturbs a demonstrator while it is recorded; these demonstrations are "
                "already recorded: pass demonstration_noise=0, or the demonstrator itself."
            )
        if isinstance(demonstrations, MultiAgentReplayBuffer):
            buffer = demonstrations
        elif isinstance(demonstrations, Mapping):
            buffer = dataset_to_buffer(demonstrations, self.env)
        else:
            buffer = collect_demonstrations(
                self.env, demonstrations, n_transitions, seed=seed, noise_std=demonstration_noise
            )
            self._last_obs = None  # the recording moved the env on: `learn` resets it
        if buffer.observation_space.shape != self.observation_space.shape:
            raise ValueError(
                f"The demonstrations have observations {buffer.observation_space.shape}, the model "
                f"{self.observation_space.shape}."
            )
        self.demonstration_buffer = buffer
        self.anchor_active = True
        self.anchor_alpha, self.anchor_decay_steps = anchor_alpha, anchor_decay_steps
        self.query_demonstrator = anchor_demonstrator is not None
        self.anchor_demonstrator = anchor_demonstrator
        if copy_to_replay:
            copy_demonstrations(buffer, self.replay_buffer)
        self.policy.set_training_mode(True)
        self._clone_actors(buffer, bc_steps, bc_learning_rate)
        self._warm_up_critics(buffer, critic_warmup_steps)
        self._warm_start_updates = self._n_updates
        self.learning_starts = 0
        return self

    def _sample_demonstrations(self, batch_size: int) -> MultiAgentReplayBufferSamples:
        """A batch of recorded demonstrations, normalized as the replay batches are."""
        assert self.demonstration_buffer is not None
        return self.demonstration_buffer.sample(batch_size, env=self._vec_normalize_env)

    def _clone_actors(self, demonstrations: MultiAgentReplayBuffer, steps: int, learning_rate: float) -> None:
        """Behaviour cloning: the actors regress onto the demonstrated actions; the targets are synced after."""
        params = list(self.actor.parameters())
        optimizer = th.optim.Adam(params, lr=learning_rate)
        for _ in range(steps):
            demo = demonstrations.sample(self.batch_size, env=self._vec_normalize_env)
            loss = (self.actor(demo.observations) - demo.actions).pow(2).mean(dim=(0, 2)).sum()
            optimizer.zero_grad(set_to_none=False)
            loss.backward(inputs=params)
            optimizer.step()
        self.actor_target.load_state_dict(self.actor.state_dict())

    def _warm_up_critics(self, demonstrations: MultiAgentReplayBuffer, steps: int) -> None:
        """TD steps of the critics alone on the demonstrations, targets following softly."""
        params = self.policy.critic_parameters()
        for _ in range(steps):
            critic_loss, _ = self._critic_loss(demonstrations.sample(self.batch_size, env=self._vec_normalize_env))
            self._step(critic_loss, self.critic.optimizer, params)
            self.policy.soft_update_targets(self.tau, critics_only=True)

    def _anchor_weight(self) -> float:
        """
        The weight of the demonstration anchor now: 1, decayed linearly to 0 over ``anchor_decay_steps``
        updates after the warm start; 0 without a warm start.
        """
        # Models saved before `anchor_active` existed: a queried demonstrator says it was warm-started.
        if not (self.anchor_active or self.query_demonstrator):
            return 0.0
        if self.anchor_decay_steps is None:
            return 1.0
        return max(0.0, 1.0 - (self._n_updates - self._warm_start_updates) / self.anchor_decay_steps)

    def _check_anchor_restored(self) -> None:
        """:raises ValueError: the anchor is on, but its demonstrations (or queried demonstrator) are not loaded"""
        if self.query_demonstrator and self.anchor_demonstrator is None:
            raise ValueError(
                "This model was warm-started with an anchor_demonstrator, which is not saved with it: set "
                "model.anchor_demonstrator = <the demonstrator> after loading, before training "
                "(or model.drop_anchor() to train without the anchor)."
            )
        if not self.query_demonstrator and self.demonstration_buffer is None:
            raise ValueError(
                "This model was warm-started and its anchor is still on, but its demonstration buffer is not "
                "loaded: load it with model.load_replay_buffer(path) (it is saved beside the replay buffer, as "
                f"<stem>{DEMONSTRATIONS_SUFFIX}) or model.load_demonstration_buffer(path), or call "
                "model.drop_anchor() to train without the anchor."
            )

    def drop_anchor(self) -> None:
        """Turn the warm start's anchor off for the rest of training: the actor loss becomes the plain ``-Q_i``."""
        self.anchor_active = self.query_demonstrator = False
        self.anchor_demonstrator = None

    def _anchor_batch(self, data: MultiAgentReplayBufferSamples, batch_size: int) -> MultiAgentReplayBufferSamples:
        """
        The anchor's batch: recorded demonstrations, or with ``query_demonstrator`` the replay batch ``data``
        labelled with the demonstrator's actions (normalized to ``[-1, 1]``).

        :param data: the replay batch of this update
        :param batch_size: the size of a batch of recorded demonstrations
        :return: a batch whose ``observations`` and ``actions`` the anchor regresses the actors onto
        """
        self._check_anchor_restored()
        if not self.query_demonstrator:
            return self._sample_demonstrations(batch_size)
        obs = data.observations.cpu().numpy()
        if self._vec_normalize_env is not None:  # the demonstrator reads raw observations
            obs = cast(np.ndarray, self._vec_normalize_env.unnormalize_obs(obs))  # array in, array out
        actions = demonstrator_actions(self.anchor_demonstrator, obs, tuple(data.actions.shape))
        # Scaled and clipped as recorded demonstrations are: a demonstrator may overshoot its bounds.
        low, high = self.action_space.low, self.action_space.high
        labels = scale_actions(actions, low, high)
        return data._replace(actions=th.as_tensor(labels, dtype=data.actions.dtype, device=self.device))

    def save_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """
        Save the replay buffer as a pickle file and, after a warm start, the demonstration buffer beside it
        (:func:`demonstrations_path`), so that :meth:`load_replay_buffer` restores the anchor too.

        :param path: the replay buffer's file (created with its folders if necessary)
        """
        if self.demonstration_buffer is not None and not isinstance(path, (str, pathlib.Path)):
            raise ValueError(
                "This model holds a demonstration buffer, saved beside the replay buffer's file: pass a file path, "
                "or save it yourself with model.save_demonstration_buffer(<file object>)."
            )
        super().save_replay_buffer(path)
        if self.demonstration_buffer is not None:
            assert isinstance(path, (str, pathlib.Path))
            self.save_demonstration_buffer(demonstrations_path(path))

    def load_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase, truncate_last_traj: bool = True) -> None:
        """
        Load a replay buffer saved by :meth:`save_replay_buffer`, and the demonstration buffer saved beside it
        if there is one (unpickling trusts the files).

        :param path: the replay buffer's file
        :param truncate_last_traj: SB3's option for ``HerReplayBuffer`` (not used by the multi-agent buffers)
        """
        super().load_replay_buffer(path, truncate_last_traj)
        if isinstance(path, (str, pathlib.Path)):
            beside = demonstrations_path(path)
            if beside.is_file():
                self.load_demonstration_buffer(beside)

    def save_demonstration_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """
        Save the demonstration buffer (a pickle, like SB3's replay buffer).

        :param path: the file
        """
        if self.demonstration_buffer is None:
            raise ValueError("This model has no demonstration buffer: it was not warm-started.")
        save_to_pkl(path, self.demonstration_buffer, self.verbose)

    def load_demonstration_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """
        Load a demonstration buffer saved by :meth:`save_demonstration_buffer` (unpickling trusts the file);
        the anchor term then uses it.

        :param path: the file
        """
        buffer = load_from_pkl(path, self.verbose)
        if not isinstance(buffer, MultiAgentReplayBuffer):
            raise TypeError(f"{path} holds a {type(buffer).__name__}, not a MultiAgentReplayBuffer.")
        if buffer.observation_space.shape != self.observation_space.shape:
            raise ValueError(
                f"The demonstration buffer in {path} has observations {buffer.observation_space.shape}, the model "
                f"{self.observation_space.shape}."
            )
        self.demonstration_buffer = buffer

    def _excluded_save_params(self) -> list[str]:
        # The buffer is saved beside the replay buffer; a demonstrator may be any callable.
        return [*super()._excluded_save_params(), "demonstration_buffer", "anchor_demonstrator"]
