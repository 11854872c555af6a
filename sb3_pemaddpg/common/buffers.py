"""Replay buffers of joint multi-agent transitions, uniform and prioritized (PE-MADDPG, section 3.2)."""

from __future__ import annotations

from typing import Any, NamedTuple, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

#: How the per-agent |TD errors| of one joint transition become its priority.
TD_AGGREGATIONS = {
    "mean": lambda errors: errors.mean(axis=1),
    "max": lambda errors: errors.max(axis=1),
    "sum": lambda errors: errors.sum(axis=1),
    "l2": lambda errors: np.sqrt((errors**2).sum(axis=1)),
}


class MultiAgentReplayBufferSamples(NamedTuple):
    """
    A mini-batch of joint transitions.

    :param observations: shape ``(batch, n_agents, obs_dim)``
    :param actions: normalized actions, shape ``(batch, n_agents, act_dim)``
    :param next_observations: shape ``(batch, n_agents, obs_dim)``
    :param dones: 1 for terminal transitions (timeouts excluded), shape ``(batch, 1)``
    :param rewards: per-agent rewards, shape ``(batch, n_agents)``
    :param weights: importance-sampling weights (ones without prioritization), shape ``(batch, 1)``
    :param indices: the sampled transitions' keys for ``update_priorities``, shape ``(batch,)`` (numpy)
    """

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    weights: th.Tensor
    indices: np.ndarray


class MultiAgentReplayBuffer(ReplayBuffer):
    """
    SB3's ``ReplayBuffer`` for the stacked multi-agent env: one row is one joint transition,
    observations ``(n_agents, obs_dim)``, actions ``(n_agents, act_dim)`` and one reward per agent, read
    from ``info["agent_rewards"]`` (see :class:`~sb3_pemaddpg.common.env_adapter.ParallelEnvToGymEnv`).

    :param buffer_size: the number of joint transitions kept (over all envs)
    :param observation_space: the stacked observation space ``Box(n_agents, obs_dim)``
    :param action_space: the stacked action space ``Box(n_agents, act_dim)``
    :param device: the PyTorch device of the sampled tensors
    :param n_envs: the number of parallel envs
    :param optimize_memory_usage: SB3's memory-efficient variant (needs ``handle_timeout_termination=False``)
    :param handle_timeout_termination: bootstrap through timeouts (``TimeLimit.truncated``)
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
    ):
        for name, space in (("observation", observation_space), ("action", action_space)):
            if not isinstance(space, spaces.Box) or len(space.shape) != 2:
                raise ValueError(
                    f"The multi-agent buffer needs a stacked Box(n_agents, dim) {name} space, got {space}. "
                    "Wrap the PettingZoo env with sb3_pemaddpg.make_stacked_vec_env."
                )
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=optimize_memory_usage,
            handle_timeout_termination=handle_timeout_termination,
        )
        assert isinstance(action_space, spaces.Box)  # checked above
        self.n_agents, self.agent_action_dim = action_space.shape
        self.rewards = np.zeros((self.buffer_size, self.n_envs, self.n_agents), dtype=np.float32)

    def __getstate__(self) -> dict[str, Any]:
        # A buffer that is not full pickles its filled rows only (save_replay_buffer, checkpoints): a
        # 200 000-row buffer 2 000 steps into a run is 1 % of its size. Unpickling allocates the rest again.
        state = self.__dict__.copy()
        if not self.full:
            trimmed = [
                key
                for key, value in state.items()
                if isinstance(value, np.ndarray) and value.ndim > 0 and value.shape[0] == self.buffer_size
            ]
            for key in trimmed:
                state[key] = state[key][: self.pos]
            state["_trimmed_arrays"] = trimmed
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        for key in state.pop("_trimmed_arrays", []):
            filled = state[key]
            state[key] = np.zeros((state["buffer_size"], *filled.shape[1:]), dtype=filled.dtype)
            state[key][: len(filled)] = filled
        self.__dict__.update(state)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """
        Store one joint transition per env.

        :param obs: shape ``(n_envs, n_agents, obs_dim)``
        :param next_obs: shape ``(n_envs, n_agents, obs_dim)``
        :param action: normalized actions, shape ``(n_envs, n_agents, act_dim)``
        :param reward: the team reward, shape ``(n_envs,)``; the stored rewards are the agents' own,
            from ``infos[i]["agent_rewards"]``
        :param done: shape ``(n_envs,)``
        :param infos: the envs' infos
        """
        try:
            agent_rewards = np.stack([info["agent_rewards"] for info in infos])
        except KeyError as error:
            raise KeyError(
                "The infos have no 'agent_rewards': the multi-agent buffer needs the stacked env adapter "
                "(sb3_pemaddpg.make_stacked_vec_env), which reports each agent's reward."
            ) from error
        super().add(obs, next_obs, action, agent_rewards, done, infos)

    def sample(  # type: ignore[override]
        self, batch_size: int, env: VecNormalize | None = None
    ) -> MultiAgentReplayBufferSamples:
        """
        SB3's uniform sampling, typed: the samples are the joint transitions of :meth:`_get_samples`.

        :param batch_size: the number of transitions
        :param env: a ``VecNormalize`` to normalize the observations with
        :return: the samples (unit weights)
        """
        return cast(MultiAgentReplayBufferSamples, super().sample(batch_size, env=env))

    def _get_samples(  # type: ignore[override]
        self,
        batch_inds: np.ndarray,
        env: VecNormalize | None = None,
        env_indices: np.ndarray | None = None,
        weights: np.ndarray | None = None,
    ) -> MultiAgentReplayBufferSamples:
        if env_indices is None:
            env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        if weights is None:
            weights = np.ones(len(batch_inds), dtype=np.float32)
        if self.optimize_memory_usage:
            next_obs = self.observations[(batch_inds + 1) % self.buffer_size, env_indices]
        else:
            next_obs = self.next_observations[batch_inds, env_indices]
        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        data = (
            self._normalize_obs(self.observations[batch_inds, env_indices], env),
            self.actions[batch_inds, env_indices].reshape(len(batch_inds), self.n_agents, self.agent_action_dim),
            self._normalize_obs(next_obs, env),
            dones.reshape(-1, 1),
            self.rewards[batch_inds, env_indices],
            weights.astype(np.float32).reshape(-1, 1),
        )
        # The fancy indexing above already made fresh arrays: share their memory instead of copying again.
        obs_t, actions_t, next_obs_t, dones_t, rewards_t, weights_t = (
            th.from_numpy(np.ascontiguousarray(array)).to(self.device) for array in data
        )
        return MultiAgentReplayBufferSamples(
            obs_t, actions_t, next_obs_t, dones_t, rewards_t, weights_t, indices=batch_inds * self.n_envs + env_indices
        )


class SumTree:
    """
    A sum-tree over ``capacity`` leaves, vectorized with NumPy: batched updates and batched
    prefix-sum searches cost ``O(batch * log capacity)`` without a Python loop over the batch.

    :param capacity: the number of leaves (rounded up to a power of two internally)
    """

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}.")
        self.capacity = capacity
        self._n_leaves = 1 << max(int(np.ceil(np.log2(capacity))), 0)
        self._depth = int(np.log2(self._n_leaves))
        # Node k has children 2k and 2k+1; leaves live at [n_leaves, 2 n_leaves). Float64 keeps the
        # sums exact enough over millions of updates.
        self.tree = np.zeros(2 * self._n_leaves, dtype=np.float64)

    @property
    def total(self) -> float:
        return float(self.tree[1])

    def __getitem__(self, leaves: np.ndarray) -> np.ndarray:
        return self.tree[np.asarray(leaves) + self._n_leaves]

    def update(self, leaves: np.ndarray, values: np.ndarray) -> None:
        """
        Set the values of some leaves and refresh their ancestors.

        :param leaves: leaf indices in ``[0, capacity)``, shape ``(k,)``
        :param values: non-negative values, shape ``(k,)``
        """
        leaves = np.asarray(leaves, dtype=np.int64).reshape(-1)
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        if np.any(values < 0) or not np.all(np.isfinite(values)):
            raise ValueError("Sum-tree values must be finite and non-negative.")
        nodes = leaves + self._n_leaves
        self.tree[nodes] = values
        # Duplicate parents are harmless (each gets the same sum of its children), so no np.unique per level.
        for _ in range(self._depth):
            nodes //= 2
            self.tree[nodes] = self.tree[2 * nodes] + self.tree[2 * nodes + 1]

    def find(self, prefix_sums: np.ndarray) -> np.ndarray:
        """
        For each value v, the leaf i such that sum(leaves[:i]) <= v < sum(leaves[:i+1]).

        :param prefix_sums: values in ``[0, total)``, shape ``(k,)``
        :return: leaf indices, shape ``(k,)``
        """
        values = np.asarray(prefix_sums, dtype=np.float64).copy()
        nodes = np.ones(len(values), dtype=np.int64)
        for _ in range(self._depth):
            left = 2 * nodes
            left_sum = self.tree[left]
            # Rounding can leave v just above the left sum with an empty right subtree: stay left then.
            go_right = (values >= left_sum) & (self.tree[left + 1] > 0)
            values -= left_sum * go_right
            nodes = left + go_right
        return nodes - self._n_leaves


class PrioritizedMultiAgentReplayBuffer(MultiAgentReplayBuffer):
    """
    Prioritized replay of joint transitions (PE-MADDPG's first module). Each stored joint transition has
    one priority, aggregated from its agents' |TD errors|, kept in a vectorized :class:`SumTree`. New
    transitions enter at the largest priority seen so far; sampling is proportional to
    ``priority ** alpha``; the importance-sampling weights ``(n * P(i)) ** -beta`` are normalized by
    their max over the batch, so they lie in ``(0, 1]``. The algorithm anneals ``beta`` to 1 over
    training by setting :attr:`beta`.

    :param buffer_size: the number of joint transitions kept (over all envs)
    :param observation_space: the stacked observation space ``Box(n_agents, obs_dim)``
    :param action_space: the stacked action space ``Box(n_agents, act_dim)``
    :param device: the PyTorch device of the sampled tensors
    :param n_envs: the number of parallel envs
    :param optimize_memory_usage: must be ``False`` (SB3's variant shares rows between transitions,
        which breaks per-transition priorities)
    :param handle_timeout_termination: bootstrap through timeouts (``TimeLimit.truncated``)
    :param alpha: how strongly priorities shape sampling (0: uniform)
    :param beta: the initial importance-sampling exponent
    :param td_aggregation: how the agents' |TD errors| become one priority: "mean", "max", "sum" or "l2"
    :param epsilon: added to every priority so that no transition becomes unreachable
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        alpha: float = 0.6,
        beta: float = 0.4,
        td_aggregation: str = "mean",
        epsilon: float = 1e-6,
    ):
        if optimize_memory_usage:
            raise ValueError(
                "optimize_memory_usage=True cannot be combined with prioritized replay: the memory-efficient "
                "buffer shares rows between consecutive transitions. Set optimize_memory_usage=False."
            )
        if td_aggregation not in TD_AGGREGATIONS:
            raise ValueError(f"Unknown td_aggregation {td_aggregation!r}; choose one of {sorted(TD_AGGREGATIONS)}.")
        if alpha < 0:
            raise ValueError(f"alpha must be >= 0, got {alpha}.")
        if not 0 <= beta <= 1:
            raise ValueError(f"beta must lie in [0, 1], got {beta}.")
        if epsilon <= 0:
            raise ValueError(f"epsilon must be > 0, got {epsilon}.")
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            handle_timeout_termination=handle_timeout_termination,
        )
        self.alpha = alpha
        self.beta = beta
        self.td_aggregation = td_aggregation
        self.epsilon = epsilon
        self.max_priority = 1.0
        # One leaf per stored transition, keyed pos * n_envs + env.
        self.tree = SumTree(self.buffer_size * self.n_envs)

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        leaves = self.pos * self.n_envs + np.arange(self.n_envs)
        super().add(obs, next_obs, action, reward, done, infos)
        self.tree.update(leaves, np.full(self.n_envs, self.max_priority**self.alpha))

    def sample(  # type: ignore[override]
        self, batch_size: int, env: VecNormalize | None = None
    ) -> MultiAgentReplayBufferSamples:
        """
        Sample joint transitions proportionally to their priorities (stratified over the batch).

        :param batch_size: the number of transitions
        :param env: a ``VecNormalize`` to normalize the observations with
        :return: the samples, with importance-sampling weights and the keys for :meth:`update_priorities`
        """
        n_stored = self.size() * self.n_envs
        if n_stored == 0:
            raise RuntimeError("Cannot sample from an empty replay buffer.")
        total = self.tree.total
        # One uniform draw per equal slice of the total mass: lower variance than i.i.d. draws.
        bounds = (np.arange(batch_size) + np.random.uniform(size=batch_size)) * (total / batch_size)
        leaves = self.tree.find(np.minimum(bounds, np.nextafter(total, 0)))
        probabilities = self.tree[leaves] / total
        weights = (n_stored * probabilities) ** (-self.beta)
        weights /= weights.max()
        return self._get_samples(leaves // self.n_envs, env=env, env_indices=leaves % self.n_envs, weights=weights)

    def update_priorities(self, indices: np.ndarray, td_errors: np.ndarray | th.Tensor) -> None:
        """
        Give sampled transitions new priorities from their agents' TD errors.

        :param indices: the keys returned in ``samples.indices``, shape ``(batch,)``
        :param td_errors: the per-agent TD errors of these transitions, shape ``(batch, n_agents)``
        """
        if isinstance(td_errors, th.Tensor):
            td_errors = td_errors.detach().cpu().numpy()
        td_errors = np.abs(np.asarray(td_errors, dtype=np.float64))
        if td_errors.shape != (len(indices), self.n_agents):
            raise ValueError(
                f"td_errors must have shape (batch, n_agents) = ({len(indices)}, {self.n_agents}), "
                f"got {td_errors.shape}."
            )
        priorities = TD_AGGREGATIONS[self.td_aggregation](td_errors) + self.epsilon
        self.max_priority = max(self.max_priority, float(priorities.max()))
        self.tree.update(indices, priorities**self.alpha)
