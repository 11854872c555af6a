"""Turn a PettingZoo ``ParallelEnv`` into the stacked single-env form that SB3 understands.

One ``step`` of the adapter is one joint transition of all agents: observations are stacked into an
``(n_agents, obs_dim)`` array, actions are read from an ``(n_agents, act_dim)`` array, and the scalar
reward SB3's ``Monitor`` logs is the team reward (the mean over agents). The per-agent rewards travel in
``info["agent_rewards"]``, which the multi-agent replay buffers store. Because the adapter is a plain
``gymnasium.Env``, SB3's own ``DummyVecEnv``/``SubprocVecEnv``, ``Monitor``, seeding, time-limit handling
and ``EvalCallback`` work unchanged.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import AECEnv, ParallelEnv
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

#: Attribute names under which PettingZoo envs commonly expose their episode length.
_EPISODE_LENGTH_ATTRIBUTES = ("max_steps", "max_cycles", "max_episode_steps")
#: Per-agent info keys lifted to the stacked info on an episode's last step.
EPISODE_END_KEYS = ("is_success", "episode_metrics")


def check_parallel_env(env: Any) -> None:
    """
    Refuse anything but a PettingZoo ``ParallelEnv``, with the fix in the message.

    :param env: the env to check
    """
    if isinstance(env, AECEnv):
        raise TypeError(
            "Got a PettingZoo AEC env; the multi-agent algorithms need a ParallelEnv. Convert it with "
            "`pettingzoo.utils.conversions.aec_to_parallel(env)` or use the module's `parallel_env()`."
        )
    if not isinstance(env, ParallelEnv) and not (hasattr(env, "possible_agents") and hasattr(env, "step")):
        raise TypeError(f"Expected a PettingZoo ParallelEnv, got {type(env).__name__}.")


def pad_parallel_env(env: ParallelEnv) -> ParallelEnv:
    """
    Pad every agent's observation and action space to the largest one with SuperSuit
    (``pad_observations_v0`` / ``pad_action_space_v0``) so that the agents can be stacked.

    :param env: a PettingZoo parallel env whose agents have 1-D ``Box`` spaces of different sizes
    :return: the wrapped env
    """
    import supersuit as ss

    return ss.pad_action_space_v0(ss.pad_observations_v0(env))


class ParallelEnvToGymEnv(gym.Env):
    """
    A PettingZoo ``ParallelEnv`` seen as one ``gymnasium.Env`` with stacked agent axes.

    Observation space ``Box(n_agents, obs_dim)``, action space ``Box(n_agents, act_dim)`` (the agents'
    own bounds, stacked), reward = mean of the agents' rewards. ``info`` carries ``agent_rewards``
    (shape ``(n_agents,)``), ``agent_infos`` (the env's per-agent info dicts), ``state`` (the global
    state, when the env implements ``state()``), and on the last step ``is_success`` and
    ``episode_metrics`` lifted from the agents' infos.

    :param env: the PettingZoo parallel env; every agent needs a ``Box`` observation and action space
        of the same shape (pass ``pad_spaces=True`` to pad different ones)
    :param pad_spaces: pad agents' spaces of different sizes with SuperSuit instead of raising
    """

    metadata = {"render_modes": ["human", "rgb_array"]}
    observation_space: spaces.Box
    action_space: spaces.Box

    def __init__(self, env: ParallelEnv, pad_spaces: bool = False):
        check_parallel_env(env)
        # Each agent's own sizes, before any padding: `predict` pads and unpads with them.
        self.agent_observation_sizes = {
            agent: int(np.prod(env.observation_space(agent).shape)) for agent in env.possible_agents
        }
        self.agent_action_sizes = {agent: int(np.prod(env.action_space(agent).shape)) for agent in env.possible_agents}
        if pad_spaces:
            env = pad_parallel_env(env)
        self.parallel_env = env
        self.possible_agents: list[str] = list(env.possible_agents)
        if len(self.possible_agents) == 0:
            raise ValueError("The env has no agents (`possible_agents` is empty).")
        obs_spaces = [env.observation_space(agent) for agent in self.possible_agents]
        act_spaces = [env.action_space(agent) for agent in self.possible_agents]
        for kind, agent_spaces in (("observation", obs_spaces), ("action", act_spaces)):
            for agent, space in zip(self.possible_agents, agent_spaces):
                if not isinstance(space, spaces.Box) or len(space.shape) != 1:
                    raise TypeError(
                        f"Agent {agent!r} has a {kind} space {space}; the multi-agent algorithms need 1-D Box "
                        f"{kind} spaces "
                        "(continuous control). Discrete actions are not supported."
                    )
            shapes = {space.shape for space in agent_spaces}
            if len(shapes) > 1:
                raise ValueError(
                    f"The agents' {kind} spaces differ in shape ({sorted(shapes)}); stacking needs one shape. "
                    "Pass `pad_spaces=True` (SuperSuit's pad_observations_v0 / pad_action_space_v0) "
                    "or pad them in the env."
                )
        self.observation_space = spaces.Box(
            low=np.stack([s.low for s in obs_spaces]),
            high=np.stack([s.high for s in obs_spaces]),
            dtype=obs_spaces[0].dtype,
        )
        self.action_space = spaces.Box(
            low=np.stack([s.low for s in act_spaces]),
            high=np.stack([s.high for s in act_spaces]),
            dtype=np.float32,
        )
        self.render_mode = getattr(env, "render_mode", None)
        # PettingZoo's base `state()` raises NotImplementedError; any other error inside it is the env's bug
        # and surfaces (it must not silently switch the global state off for the rest of the run).
        self._has_state = callable(getattr(env, "state", None))

    @property
    def n_agents(self) -> int:
        return len(self.possible_agents)

    @property
    def max_episode_steps(self) -> int | None:
        """The wrapped env's episode length (``max_steps``/``max_cycles``), or ``None`` when unknown."""
        for env in (self.parallel_env, getattr(self.parallel_env, "unwrapped", None)):
            for name in _EPISODE_LENGTH_ATTRIBUTES:
                value = getattr(env, name, None)
                if isinstance(value, (int, np.integer)) and value > 0:
                    return int(value)
        return None

    def _stack_obs(self, observations: dict[str, np.ndarray]) -> np.ndarray:
        return np.stack([observations[agent] for agent in self.possible_agents]).astype(
            self.observation_space.dtype, copy=False
        )

    def _global_state(self) -> np.ndarray | None:
        if not self._has_state:
            return None
        try:
            return np.asarray(self.parallel_env.state())
        except NotImplementedError:
            self._has_state = False
            return None

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        observations, agent_infos = self.parallel_env.reset(seed=seed, options=options)
        info: dict[str, Any] = {"agent_infos": agent_infos}
        state = self._global_state()
        if state is not None:
            info["state"] = state
        return self._stack_obs(observations), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        action = np.asarray(action, dtype=np.float32)
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"Expected a stacked action of shape {self.action_space.shape} (n_agents, act_dim), got {action.shape}."
            )
        if not np.all(np.isfinite(action)):
            bad = [agent for i, agent in enumerate(self.possible_agents) if not np.all(np.isfinite(action[i]))]
            raise ValueError(
                f"NaN or infinite actions for agents {bad}: the policy diverged or its input holds NaN. Check the "
                "observations and the learning rates (max_grad_norm clips exploding gradients)."
            )
        live_agents = list(self.parallel_env.agents)
        observations, rewards, terminations, truncations, agent_infos = self.parallel_env.step(
            {agent: action[i] for i, agent in enumerate(self.possible_agents) if agent in live_agents}
        )
        missing = [agent for agent in self.possible_agents if agent not in observations]
        if missing:
            raise RuntimeError(
                f"Agents {missing} left the episode before the others; stacked training needs every agent "
                "at every step. Wrap the env with `supersuit.black_death_v3` (dead agents observe zeros)."
            )
        agent_rewards = np.array([rewards[agent] for agent in self.possible_agents], dtype=np.float32)
        ended = [terminations[agent] or truncations[agent] for agent in self.possible_agents]
        if any(ended) and not all(ended):
            raise RuntimeError(
                "Some agents ended their episode while others go on; wrap the env with "
                "`supersuit.black_death_v3` so that all agents end together."
            )
        # As in gymnasium, a termination takes precedence over a truncation on the same step; a timeout alone is
        # a truncation (bootstrapped), not a terminal state.
        terminated = all(ended) and any(terminations[agent] for agent in self.possible_agents)
        truncated = all(ended) and not terminated
        info: dict[str, Any] = {
            "agent_rewards": agent_rewards,
            "agent_infos": agent_infos,
            "agent_terminations": terminations,
            "agent_truncations": truncations,
        }
        state = self._global_state()
        if state is not None:
            info["state"] = state
        if terminated or truncated:
            for key in EPISODE_END_KEYS:
                for agent in self.possible_agents:
                    if key in agent_infos.get(agent, {}):
                        info[key] = agent_infos[agent][key]
                        break
        return self._stack_obs(observations), float(agent_rewards.mean()), terminated, truncated, info

    def render(self) -> Any:
        return self.parallel_env.render()

    def close(self) -> None:
        self.parallel_env.close()


def make_stacked_vec_env(
    env_fn: Callable[[], ParallelEnv],
    n_envs: int = 1,
    seed: int | None = None,
    vec_env_cls: type[DummyVecEnv] | type[SubprocVecEnv] | None = None,
    vec_env_kwargs: dict[str, Any] | None = None,
    monitor_dir: str | None = None,
    pad_spaces: bool = False,
) -> VecEnv:
    """
    Build a VecEnv of ``n_envs`` stacked copies of a PettingZoo parallel env (each wrapped in SB3's
    ``Monitor``), ready for :class:`~sb3_pemaddpg.PEMADDPG`.

    :param env_fn: a function with no argument that returns a new ``ParallelEnv``
    :param n_envs: the number of env copies
    :param seed: the seed of the first copy (copy ``i`` gets ``seed + i``)
    :param vec_env_cls: ``DummyVecEnv`` (default) or ``SubprocVecEnv``
    :param vec_env_kwargs: keyword arguments of the VecEnv class (e.g. ``start_method``)
    :param monitor_dir: where ``Monitor`` writes its CSV files (``None``: no file)
    :param pad_spaces: pad the agents' spaces with SuperSuit when they differ
    :return: the VecEnv, observation shape ``(n_envs, n_agents, obs_dim)``
    """
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}.")
    return make_vec_env(
        lambda: ParallelEnvToGymEnv(env_fn(), pad_spaces=pad_spaces),
        n_envs=n_envs,
        seed=seed,
        vec_env_cls=vec_env_cls or DummyVecEnv,
        vec_env_kwargs=vec_env_kwargs,
        monitor_dir=monitor_dir,
    )


def is_stacked_vec_env(env: VecEnv) -> bool:
    """Whether ``env`` has the stacked multi-agent form ``Box(n_agents, obs_dim)`` / ``Box(n_agents, act_dim)``."""
    obs_space, act_space = env.observation_space, env.action_space
    return (
        isinstance(obs_space, spaces.Box)
        and isinstance(act_space, spaces.Box)
        and len(obs_space.shape) == 2
        and len(act_space.shape) == 2
        and obs_space.shape[0] == act_space.shape[0]
    )
