"""Tiny multi-agent PettingZoo probe environments with known optimal values (after AgileRL's probe envs).

Each probe isolates one thing a learner must get right; a learner that does not learn cannot pass.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv


class ProbeParallelEnv(ParallelEnv):
    """
    Base of the probes: ``n_agents`` agents with ``Box(-1, 1, (obs_dim,))`` observations and
    ``Box(-1, 1, (act_dim,))`` actions, episodes of ``episode_length`` steps ending in termination.

    :param n_agents: the number of agents
    :param obs_dim: the observation width
    :param act_dim: the action width
    :param episode_length: the steps per episode
    :param truncate: end episodes by truncation instead of termination
    """

    metadata = {"name": "probe_v0", "render_modes": []}

    def __init__(
        self, n_agents: int = 2, obs_dim: int = 3, act_dim: int = 1, episode_length: int = 1, truncate: bool = False
    ):
        self.possible_agents = [f"agent_{i}" for i in range(n_agents)]
        self.agents: list[str] = []
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.episode_length = self.max_cycles = episode_length
        self.truncate = truncate
        self._rng = np.random.default_rng()
        self._t = 0

    @functools.cache  # noqa: B019 (PettingZoo's own idiom)
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (self.obs_dim,), np.float32)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (self.act_dim,), np.float32)

    def _observations(self) -> dict[str, np.ndarray]:
        return {agent: self._obs[i] for i, agent in enumerate(self.possible_agents)}

    def _new_observations(self) -> np.ndarray:
        n = len(self.possible_agents)
        return self._rng.uniform(-1, 1, (n, self.obs_dim)).astype(np.float32)

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self._t = 0
        self._obs = self._new_observations()
        return self._observations(), {agent: {} for agent in self.agents}

    def state(self) -> np.ndarray:
        return self._obs.reshape(-1)

    def rewards(self, actions: np.ndarray) -> tuple[np.ndarray, bool]:
        """Per-agent rewards of the stacked actions, and whether the step counts as a success."""
        raise NotImplementedError

    def step(self, actions: dict[str, np.ndarray]):
        stacked = np.stack([np.asarray(actions[agent], dtype=np.float32) for agent in self.possible_agents])
        rewards, success = self.rewards(stacked)
        self._t += 1
        done = self._t >= self.episode_length
        self._obs = self._new_observations()
        terminations = {agent: done and not self.truncate for agent in self.agents}
        truncations = {agent: done and self.truncate for agent in self.agents}
        infos = {agent: ({"is_success": bool(success)} if done else {}) for agent in self.agents}
        observations = self._observations()
        reward_dict = {agent: float(rewards[i]) for i, agent in enumerate(self.agents)}
        if done:
            self.agents = []
        return observations, reward_dict, terminations, truncations, infos


class TargetActionProbe(ProbeParallelEnv):
    """
    One-step episodes; agent i's reward is ``-(a_i - t_i(o_i))^2`` with ``t_i = 0.5 * o_i[0]`` for agent 0
    and ``-0.5 * o_i[0]`` for the others. Known values: ``Q_i(o, a) = -(a_i - t_i)^2``, optimum ``a_i = t_i``.
    """

    def targets(self, obs: np.ndarray) -> np.ndarray:
        signs = np.where(np.arange(len(obs)) == 0, 0.5, -0.5)
        return (signs * obs[:, 0])[:, None]

    def rewards(self, actions: np.ndarray) -> tuple[np.ndarray, bool]:
        errors = ((actions - self.targets(self._obs)) ** 2).sum(axis=1)
        return -errors, bool(errors.max() < 0.05)


class CooperativeProbe(ProbeParallelEnv):
    """
    One-step episodes with a shared reward ``-(a_0 + a_1 - 0.5)^2`` for both agents: a critic can only
    predict it from both agents' actions. Known values ``Q_i(o, a) = -(a_0 + a_1 - 0.5)^2``.
    """

    def __init__(self, **kwargs):
        super().__init__(n_agents=2, **kwargs)

    def rewards(self, actions: np.ndarray) -> tuple[np.ndarray, bool]:
        reward = -float((actions[:, 0].sum() - 0.5) ** 2)
        return np.full(2, reward), reward > -0.01


class DiscountProbe(ProbeParallelEnv):
    """
    Two-step episodes, the observation tells the step (``o[0] = -1`` then ``+1``), reward 1 on the last step
    only, actions ignored. Known values ``Q(first step) = gamma``, ``Q(last step) = 1``.
    """

    def __init__(self, **kwargs):
        kwargs.setdefault("episode_length", 2)
        super().__init__(**kwargs)

    def _new_observations(self) -> np.ndarray:
        obs = np.zeros((len(self.possible_agents), self.obs_dim), dtype=np.float32)
        obs[:, 0] = -1.0 if self._t == 0 else 1.0
        return obs

    def rewards(self, actions: np.ndarray) -> tuple[np.ndarray, bool]:
        return np.full(len(self.possible_agents), 1.0 if self._t == self.episode_length - 1 else 0.0), True


class FixedOutcomeProbe(ProbeParallelEnv):
    """Episodes of ``episode_length`` steps that always succeed (or always fail): drives the adaptive noise."""

    def __init__(self, success: bool = True, report_success: bool = True, **kwargs):
        kwargs.setdefault("episode_length", 5)
        super().__init__(**kwargs)
        self.success, self.report_success = success, report_success

    def rewards(self, actions: np.ndarray) -> tuple[np.ndarray, bool]:
        return np.zeros(len(self.possible_agents)), self.success

    def step(self, actions):
        result = super().step(actions)
        if not self.report_success:
            for info in result[4].values():
                info.pop("is_success", None)
        return result


class ConstantTargetProbe(ProbeParallelEnv):
    """
    One-step episodes; every agent's reward is ``-(a_i - target)^2`` whatever it observes: the optimum is
    the constant action ``target``, inside the action range (a saturated actor must come back from a bound).

    :param target: the optimal action
    :param kwargs: see :class:`ProbeParallelEnv`
    """

    def __init__(self, target: float = 0.5, **kwargs):
        super().__init__(**kwargs)
        self.target = target

    def rewards(self, actions: np.ndarray) -> tuple[np.ndarray, bool]:
        errors = ((actions - self.target) ** 2).sum(axis=1)
        return -errors, bool(errors.max() < 0.01)


# Probes of the agents-as-envs VecEnv and of the DDPG and MAPPO baselines (one learner per agent).


class TargetProbeEnv(ParallelEnv):
    """
    One-step episodes; agent ``i`` observes its one-hot id and is rewarded ``-(a - target_i)^2``.

    The targets differ per agent, so only a shared policy that reads the id solves it (best return 0;
    a policy blind to the id gets at best ``-var(targets)``, here ``-0.25``).

    :param targets: the target action of each agent (one agent per target)
    """

    metadata = {"render_modes": [], "name": "target_probe_v0"}

    def __init__(self, targets: tuple[float, ...] = (-0.5, 0.5)):
        self.targets = np.asarray(targets, dtype=np.float32)
        self.possible_agents = [f"agent_{i}" for i in range(len(targets))]
        self.agents: list[str] = []
        self.render_mode = None
        self.state_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (len(self.possible_agents),), np.float32)

    def action_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (1,), np.float32)

    def _obs(self) -> dict[str, np.ndarray]:
        eye = np.eye(len(self.possible_agents), dtype=np.float32)
        return {agent: eye[i] for i, agent in enumerate(self.possible_agents)}

    def state(self) -> np.ndarray:
        return np.zeros(1, dtype=np.float32)

    def reset(self, seed: int | None = None, options: dict | None = None):
        self.agents = list(self.possible_agents)
        return self._obs(), {agent: {} for agent in self.agents}

    def step(self, actions: dict[str, np.ndarray]):
        rewards = {
            agent: -float((np.clip(actions[agent][0], -1, 1) - self.targets[i]) ** 2)
            for i, agent in enumerate(self.possible_agents)
        }
        obs = self._obs()
        terminations = {agent: True for agent in self.agents}
        truncations = {agent: False for agent in self.agents}
        infos = {agent: {"is_success": rewards[agent] > -0.01} for agent in self.agents}
        self.agents = []
        return obs, rewards, terminations, truncations, infos


class CountingProbeEnv(ParallelEnv):
    """
    Agent ``i`` observes ``[i, t, noise]`` and gets reward ``10 * i + t + a_0`` at step ``t`` (1-based).

    Episodes are truncated after ``max_steps`` steps, or terminated at step ``terminate_at`` when given;
    with ``stagger=True`` the first agent terminates one step before the others (not allowed). The noise
    is drawn from the reset seed, so seeding is observable. ``state()`` is ``[-t, t / 2]``.

    :param n_agents: number of agents
    :param max_steps: the time limit (a truncation)
    :param terminate_at: the step at which the episode terminates, ``None``: never
    :param stagger: let the first agent terminate one step before the others
    """

    metadata = {"render_modes": [], "name": "counting_probe_v0"}

    def __init__(self, n_agents: int = 3, max_steps: int = 4, terminate_at: int | None = None, stagger: bool = False):
        self.possible_agents = [f"agent_{i}" for i in range(n_agents)]
        self.agents: list[str] = []
        self.max_steps = max_steps
        self.terminate_at = terminate_at
        self.stagger = stagger
        self.render_mode = None
        self.state_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.t = 0
        self.noise = 0.0
        self.n_resets = 0

    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, (3,), np.float32)

    def action_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (2,), np.float32)

    def _obs(self) -> dict[str, np.ndarray]:
        return {
            agent: np.array([i, self.t, self.noise], dtype=np.float32) for i, agent in enumerate(self.possible_agents)
        }

    def state(self) -> np.ndarray:
        return np.array([-self.t, self.t / 2], dtype=np.float32)

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None or not hasattr(self, "_rng"):
            self._rng = np.random.default_rng(seed)
        self.noise = float(self._rng.random())
        self.agents = list(self.possible_agents)
        self.t = 0
        self.n_resets += 1
        return self._obs(), {agent: {"reset_info": i} for i, agent in enumerate(self.agents)}

    def step(self, actions: dict[str, np.ndarray]):
        self.t += 1
        rewards = {agent: 10.0 * i + self.t + float(actions[agent][0]) for i, agent in enumerate(self.possible_agents)}
        terminated = self.terminate_at is not None and self.t >= self.terminate_at
        truncated = not terminated and self.t >= self.max_steps
        terminations = {agent: terminated for agent in self.agents}
        truncations = {agent: truncated for agent in self.agents}
        if self.stagger and self.t == self.max_steps - 1:
            terminations[self.agents[0]] = True
        infos: dict[str, dict[str, Any]] = {agent: {"step": self.t} for agent in self.agents}
        if terminated or truncated:
            for info in infos.values():
                info["is_success"] = terminated
                info["episode_metrics"] = {"t": self.t}
        obs = self._obs()
        self.agents = [a for a in self.agents if not (terminations[a] or truncations[a])]
        return obs, rewards, terminations, truncations, infos
