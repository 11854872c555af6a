"""Tiny PettingZoo parallel envs that probe the agents-as-envs VecEnv, DDPG and MAPPO baselines."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv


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

    def __init__(
        self, n_agents: int = 3, max_steps: int = 4, terminate_at: int | None = None, stagger: bool = False
    ):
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
            agent: np.array([i, self.t, self.noise], dtype=np.float32)
            for i, agent in enumerate(self.possible_agents)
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
        rewards = {
            agent: 10.0 * i + self.t + float(actions[agent][0])
            for i, agent in enumerate(self.possible_agents)
        }
        terminated = self.terminate_at is not None and self.t >= self.terminate_at
        truncated = not terminated and self.t >= self.max_steps
        terminations = {agent: terminated for agent in self.agents}
        truncations = {agent: truncated for agent in self.agents}
        if self.stagger and self.t == self.max_steps - 1:
            terminations[self.agents[0]] = True
        infos = {agent: {"step": self.t} for agent in self.agents}
        if terminated or truncated:
            for info in infos.values():
                info["is_success"] = terminated
                info["episode_metrics"] = {"t": self.t}
        obs = self._obs()
        self.agents = [a for a in self.agents if not (terminations[a] or truncations[a])]
        return obs, rewards, terminations, truncations, infos


def simple_spread(max_cycles: int = 25) -> ParallelEnv:
    """mpe2's ``simple_spread_v3`` with continuous actions (in ``[0, 1]``) and 3 agents."""
    from mpe2 import simple_spread_v3

    return simple_spread_v3.parallel_env(continuous_actions=True, N=3, max_cycles=max_cycles)
