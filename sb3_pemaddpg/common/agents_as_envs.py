"""
"Agents as envs": a PettingZoo ``ParallelEnv`` seen as an SB3 ``VecEnv`` with one sub-env per agent.

Each agent of each env copy is one sub-env (``num_envs = n_copies * n_agents``, sub-env
``copy * n_agents + agent``) with its own observation and its own reward, so any single-agent SB3
algorithm trained on it is a set of *independent learners with shared parameters*: one model, one
policy, used by every agent. Optionally the observation carries a one-hot agent id (so that the shared
policy can tell the agents apart) and the env's global ``state()`` (for centralized critics, e.g.
:class:`~sb3_pemaddpg.mappo.MAPPO`); the layout is ``[local obs, one-hot id, state]``.

Each copy is driven through the stacked adapter :class:`~sb3_pemaddpg.common.env_adapter.ParallelEnvToGymEnv`,
which checks the spaces, requires the agents to end their episodes together, maps timeouts to
truncations and lifts ``is_success`` / ``episode_metrics``; this module only splits the agent axis.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from copy import deepcopy
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from sb3_pemaddpg.common.env_adapter import EPISODE_END_KEYS, ParallelEnvToGymEnv


class AgentsVecEnv(VecEnv):
    """
    One or more PettingZoo parallel env copies as a ``VecEnv`` whose sub-envs are the agents.

    Observation space ``Box(obs_dim [+ n_agents] [+ state_dim],)``, action space the agents' (common)
    action ``Box``. Rewards are the agents' own rewards. ``dones`` follow DummyVecEnv: when all agents of a
    copy are done (they must end together), each of its agents' infos gets ``terminal_observation`` and
    ``TimeLimit.truncated`` (``True`` for a truncation, ``False`` for a termination), plus the episode's
    ``is_success`` / ``episode_metrics`` when the env reports them, and the copy is reset. An agent's info
    also holds the env's own info dict for that agent. Wrap it with SB3's ``VecMonitor`` (as
    :func:`make_agents_vec_env` does) for the per-agent ``episode`` infos SB3 logs.

    ``get_attr`` / ``set_attr`` / ``env_method`` act on the PettingZoo env copy that owns each sub-env
    (a method is called once per copy, its result repeated for each of the copy's agents).

    :param env_fns: functions with no argument, each returning a new ``ParallelEnv`` (one per copy)
    :param agent_id: append a one-hot agent id (``n_agents`` features) to each observation
    :param global_state: append the env's flattened ``state()`` (it must define ``state_space``)
    :param pad_spaces: pad agents' spaces of different sizes with SuperSuit instead of raising
    """

    observation_space: spaces.Box
    action_space: spaces.Box

    def __init__(
        self,
        env_fns: Sequence[Callable[[], ParallelEnv]],
        agent_id: bool = False,
        global_state: bool = False,
        pad_spaces: bool = False,
    ):
        if len(env_fns) == 0:
            raise ValueError("`env_fns` is empty: pass at least one function that returns a ParallelEnv.")
        self.envs = [ParallelEnvToGymEnv(fn(), pad_spaces=pad_spaces) for fn in env_fns]
        if len({id(env.parallel_env) for env in self.envs}) != len(self.envs):
            raise ValueError(
                "The env functions returned the same ParallelEnv instance more than once; each copy needs "
                "its own instance (use a function that creates a new env at every call)."
            )
        first = self.envs[0]
        self.possible_agents: list[str] = first.possible_agents
        self.n_copies = len(self.envs)
        self.n_agents = first.n_agents
        self.agent_id = agent_id
        self.global_state = global_state

        act_low, act_high = first.action_space.low, first.action_space.high
        if not (np.all(act_low == act_low[0]) and np.all(act_high == act_high[0])):
            raise ValueError(
                "The agents' action bounds differ; one shared policy needs one action space. "
                "Rescale the actions in the env (or with a wrapper) to common bounds."
            )
        obs_low, obs_high = first.observation_space.low.min(axis=0), first.observation_space.high.max(axis=0)
        self.obs_dim = obs_low.shape[0]
        lows, highs = [obs_low], [obs_high]
        if agent_id:
            lows.append(np.zeros(self.n_agents))
            highs.append(np.ones(self.n_agents))
        #: Features the agent's own policy may see: the local observation and (if any) the agent id.
        self.actor_obs_dim = self.obs_dim + (self.n_agents if agent_id else 0)
        self.state_dim = 0
        if global_state:
            state_space = getattr(first.parallel_env, "state_space", None)
            if not isinstance(state_space, spaces.Box):
                raise ValueError(
                    f"global_state=True needs an env with `state()` and a Box `state_space`, got state_space="
                    f"{state_space!r}. Implement them in the env or pass global_state=False."
                )
            self.state_dim = int(np.prod(state_space.shape))
            lows.append(np.broadcast_to(state_space.low, state_space.shape).ravel())
            highs.append(np.broadcast_to(state_space.high, state_space.shape).ravel())
        observation_space = spaces.Box(
            low=np.concatenate(lows).astype(np.float32),
            high=np.concatenate(highs).astype(np.float32),
            dtype=np.float32,
        )
        action_space = spaces.Box(low=act_low[0], high=act_high[0], dtype=np.float32)
        self.metadata = first.metadata
        super().__init__(self.n_copies * self.n_agents, observation_space, action_space)

        self._agent_ids = np.eye(self.n_agents, dtype=np.float32)
        self.buf_obs = np.zeros((self.num_envs, *observation_space.shape), dtype=np.float32)
        self.actions: np.ndarray | None = None

    def _copy_indices(self, indices: VecEnvIndices) -> tuple[list[int], list[int]]:
        """The sub-env indices asked for, and the copy that owns each of them."""
        env_indices = list(self._get_indices(indices))
        return env_indices, [idx // self.n_agents for idx in env_indices]

    def _agent_obs(self, stacked_obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        """The per-agent observations ``(n_agents, obs_space_dim)`` of one copy."""
        parts = [stacked_obs]
        if self.agent_id:
            parts.append(self._agent_ids)
        if self.global_state:
            if "state" not in info:
                raise RuntimeError(
                    "global_state=True but the env's `state()` raised NotImplementedError; implement it in "
                    "the env or pass global_state=False."
                )
            state = np.asarray(info["state"], dtype=np.float32).ravel()
            parts.append(np.broadcast_to(state, (self.n_agents, state.shape[0])))
        return np.concatenate(parts, axis=1)

    def _save_obs(self, copy_idx: int, agent_obs: np.ndarray) -> None:
        start = copy_idx * self.n_agents
        self.buf_obs[start : start + self.n_agents] = agent_obs

    def reset(self) -> VecEnvObs:
        for copy_idx, env in enumerate(self.envs):
            # The seed and options of a copy sit at its first agent's index.
            first = copy_idx * self.n_agents
            maybe_options = {"options": self._options[first]} if self._options[first] else {}
            stacked_obs, info = env.reset(seed=self._seeds[first], **maybe_options)
            self._save_obs(copy_idx, self._agent_obs(stacked_obs, info))
            for agent_idx, agent in enumerate(self.possible_agents):
                self.reset_infos[first + agent_idx] = dict(info["agent_infos"].get(agent, {}))
        # Seeds and options are only used once, as in DummyVecEnv.
        self._reset_seeds()
        self._reset_options()
        return self.buf_obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, *self.action_space.shape):
            raise ValueError(
                f"Expected actions of shape {(self.num_envs, *self.action_space.shape)} "
                f"(n_copies * n_agents, act_dim), got {actions.shape}."
            )
        self.actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        assert self.actions is not None, "step_async() must be called before step_wait()."
        actions = self.actions.reshape(self.n_copies, self.n_agents, *self.action_space.shape)
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = []
        for copy_idx, env in enumerate(self.envs):
            stacked_obs, _, terminated, truncated, info = env.step(actions[copy_idx])
            agent_obs = self._agent_obs(stacked_obs, info)
            first = copy_idx * self.n_agents
            rewards[first : first + self.n_agents] = info["agent_rewards"]
            done = terminated or truncated
            dones[first : first + self.n_agents] = done
            for agent_idx, agent in enumerate(self.possible_agents):
                agent_info = dict(info["agent_infos"].get(agent, {}))
                agent_info["TimeLimit.truncated"] = truncated and not terminated
                if done:
                    agent_info["terminal_observation"] = agent_obs[agent_idx].copy()
                    for key in EPISODE_END_KEYS:
                        if key in info:
                            agent_info[key] = info[key]
                infos.append(agent_info)
            if done:
                stacked_obs, reset_info = env.reset()
                agent_obs = self._agent_obs(stacked_obs, reset_info)
                for agent_idx, agent in enumerate(self.possible_agents):
                    self.reset_infos[first + agent_idx] = dict(reset_info["agent_infos"].get(agent, {}))
            self._save_obs(copy_idx, agent_obs)
        return self.buf_obs.copy(), rewards, dones, deepcopy(infos)

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """
        Seed copy ``i`` with ``seed + i`` at the next reset (all agents of a copy share its seed).

        :param seed: the seed of the first copy (``None``: a random one)
        :return: the seed of each sub-env, shape ``(num_envs,)``
        """
        first_seed = super().seed(seed)[0]  # SB3 draws a random one for `None`
        assert first_seed is not None
        self._seeds = [first_seed + idx // self.n_agents for idx in range(self.num_envs)]
        return self._seeds

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        images = [env.render() for env in self.envs]
        return [images[idx // self.n_agents] for idx in range(self.num_envs)]

    def _attr_owner(self, copy_idx: int, attr_name: str) -> Any:
        """The env copy, or the env under its PettingZoo wrappers when only that one has the attribute."""
        env = self.envs[copy_idx].parallel_env
        if not hasattr(env, attr_name) and hasattr(getattr(env, "unwrapped", env), attr_name):
            return env.unwrapped
        return env

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        _, copies = self._copy_indices(indices)
        return [getattr(self._attr_owner(c, attr_name), attr_name) for c in copies]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        _, copies = self._copy_indices(indices)
        for c in dict.fromkeys(copies):
            setattr(self._attr_owner(c, attr_name), attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        _, copies = self._copy_indices(indices)
        # Once per copy: calling e.g. `reset` once per agent would step the copy n_agents times.
        results = {
            c: getattr(self._attr_owner(c, method_name), method_name)(*method_args, **method_kwargs)
            for c in dict.fromkeys(copies)
        }
        return [results[c] for c in copies]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        # The sub-envs are agents of PettingZoo envs, never gymnasium wrappers.
        env_indices, _ = self._copy_indices(indices)
        return [False for _ in env_indices]


def unwrap_agents_vec_env(env: VecEnv) -> AgentsVecEnv | None:
    """
    :param env: a VecEnv, possibly wrapped in ``VecEnvWrapper``s (``VecMonitor``, ``VecNormalize``...)
    :return: the :class:`AgentsVecEnv` under the wrappers, or ``None`` when there is none
    """
    unwrapped = env.unwrapped
    return unwrapped if isinstance(unwrapped, AgentsVecEnv) else None


def agents_per_step(env: VecEnv | None) -> int:
    """
    How many SB3 timesteps one environment step of ``env`` is: SB3 counts one per sub-env, and the sub-envs
    of an :class:`AgentsVecEnv` are agents, so that a run's files (checkpoints, snapshots, logs) divide SB3's
    counter by this to name their steps in environment steps.

    :param env: a VecEnv, possibly wrapped (``None``: a model without env)
    :return: ``n_agents`` for an :class:`AgentsVecEnv` under the wrappers, else 1
    """
    agents_env = None if env is None else unwrap_agents_vec_env(env)
    return 1 if agents_env is None else agents_env.n_agents


def make_agents_vec_env(
    env_fn: Callable[[], ParallelEnv],
    n_copies: int = 1,
    seed: int | None = None,
    agent_id: bool = False,
    global_state: bool = False,
    pad_spaces: bool = False,
    monitor_path: str | None = None,
    monitor_info_keywords: tuple[str, ...] = (),
) -> VecEnv:
    """
    Build an :class:`AgentsVecEnv` of ``n_copies`` copies of a PettingZoo parallel env, wrapped in SB3's
    ``VecMonitor`` (per-agent ``episode`` infos: ``r`` the agent's return, ``l`` the episode length).

    :param env_fn: a function with no argument that returns a new ``ParallelEnv``
    :param n_copies: the number of env copies (``num_envs = n_copies * n_agents``)
    :param seed: the seed of the first copy (copy ``i`` gets ``seed + i``), used at the first reset
    :param agent_id: append a one-hot agent id to each observation
    :param global_state: append the env's ``state()`` to each observation (centralized critics)
    :param pad_spaces: pad agents' spaces of different sizes with SuperSuit instead of raising
    :param monitor_path: where ``VecMonitor`` writes its CSV file (``None``: no file)
    :param monitor_info_keywords: info keys written to the CSV file too (e.g. ``("is_success",)``)
    :return: the VecEnv, observations of shape ``(n_copies * n_agents, obs_space_dim)``
    """
    if n_copies < 1:
        raise ValueError(f"n_copies must be >= 1, got {n_copies}.")
    vec_env = AgentsVecEnv([env_fn] * n_copies, agent_id=agent_id, global_state=global_state, pad_spaces=pad_spaces)
    if seed is not None:
        vec_env.seed(seed)
    return VecMonitor(vec_env, filename=monitor_path, info_keywords=monitor_info_keywords)
