"""Demonstrations for warm starts: joint transitions from a demonstrator policy or a recorded dataset."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, cast

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecNormalize, unwrap_vec_normalize

from sb3_pemaddpg.common.buffers import MultiAgentReplayBuffer

#: A demonstrator: ``obs (n_envs, n_agents, obs_dim) -> joint actions (n_envs, n_agents, act_dim)`` in the
#: env's action units, as a callable or an object with SB3's ``predict(obs) -> (actions, state)``.
Demonstrator = Callable[[np.ndarray], np.ndarray] | Any

#: The arrays of a recorded dataset of ``T`` joint transitions (actions in the env's units).
DATASET_KEYS = ("observations", "actions", "rewards", "next_observations", "dones")


def scale_actions(actions: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Env-unit actions onto [-1, 1], as the policy's ``scale_action`` (clipped: a demonstrator may overshoot)."""
    return np.clip(2.0 * (actions - low) / (high - low) - 1.0, -1.0, 1.0)


def unscale_actions(actions: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Actions in [-1, 1] back in the env's units, as the policy's ``unscale_action``."""
    return low + (actions + 1.0) * 0.5 * (high - low)


def demonstrator_actions(demonstrator: Demonstrator, obs: np.ndarray, expected_shape: tuple[int, ...]) -> np.ndarray:
    """
    A demonstrator's joint actions, checked.

    :param demonstrator: a callable or an object with SB3's ``predict``
    :param obs: shape ``(batch, n_agents, obs_dim)``
    :param expected_shape: ``(batch, n_agents, act_dim)``
    :return: its joint actions in the env's units, shape ``expected_shape``
    """
    if hasattr(demonstrator, "predict"):
        actions = np.asarray(demonstrator.predict(obs)[0])
    elif callable(demonstrator):
        actions = np.asarray(demonstrator(obs))
    else:
        raise TypeError(
            f"A demonstrator must be callable (obs -> joint actions) or have predict(obs); got {type(demonstrator)}."
        )
    if actions.shape != tuple(expected_shape):
        raise ValueError(
            f"The demonstrator returned actions of shape {actions.shape}, expected {tuple(expected_shape)}."
        )
    if not np.all(np.isfinite(actions)):
        raise ValueError("The demonstrator returned NaN or infinite actions.")
    return actions


def collect_demonstrations(
    env: VecEnv,
    demonstrator: Demonstrator,
    n_transitions: int,
    seed: int | None = None,
    noise_std: float = 0.0,
) -> MultiAgentReplayBuffer:
    """
    Fly a demonstrator in a stacked VecEnv and keep its joint transitions, as the algorithm's own rollouts
    would store them (normalized actions, per-agent rewards, terminal observations, timeouts not terminal).

    With ``noise_std > 0`` every action the demonstrator picks is perturbed before the env executes it, and
    the executed action is stored (DART, Laskey et al. 2017): the recorded states then include the
    demonstrator's recoveries from small errors, which behaviour cloning needs against covariate shift, and
    the critics see more than one action per state, so their action gradient at the demonstrated action is
    learned rather than extrapolated.

    :param env: a stacked VecEnv (:func:`~sb3_pemaddpg.make_stacked_vec_env`)
    :param demonstrator: the policy to record, in the env's action units
    :param n_transitions: how many joint transitions to keep (rounded up to whole rounds of the env copies)
    :param seed: seed of the env's first reset and of the noise (``None``: not reseeded, fresh noise)
    :param noise_std: std of the Gaussian noise added to the demonstrator's normalized actions (``[-1, 1]``
        units); the noisy action is clipped to the action space, as SB3 clips its exploration noise
    :return: a buffer holding exactly the recorded transitions
    """
    if n_transitions < 1:
        raise ValueError(f"n_transitions must be >= 1, got {n_transitions}.")
    if not np.isfinite(noise_std) or noise_std < 0:
        raise ValueError(f"noise_std must be a finite number >= 0, got {noise_std}.")
    action_space = cast(spaces.Box, env.action_space)  # a stacked VecEnv: Box spaces, array observations
    low, high = action_space.low, action_space.high
    rng = np.random.default_rng(seed)
    rounds = -(-n_transitions // env.num_envs)
    buffer = MultiAgentReplayBuffer(rounds, env.observation_space, env.action_space, device="cpu", n_envs=env.num_envs)
    # Under VecNormalize the demonstrator sees, and the buffer stores, raw observations (as SB3's replay
    # buffer stores them); the algorithm normalizes its samples with the current statistics.
    vec_normalize = unwrap_vec_normalize(env)
    if seed is not None:
        env.seed(seed)
    obs = _raw(cast(np.ndarray, env.reset()), vec_normalize)
    for _ in range(rounds):
        actions = demonstrator_actions(demonstrator, obs, (env.num_envs, *action_space.shape))
        if noise_std > 0:
            noisy = scale_actions(actions, low, high) + rng.normal(0.0, noise_std, actions.shape)
            actions = unscale_actions(np.clip(noisy, -1.0, 1.0), low, high)
        next_obs, rewards, dones, infos = cast(tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]], env.step(actions))
        next_obs = _raw(next_obs, vec_normalize)
        stored_next = next_obs.copy()
        for i, done in enumerate(dones):
            if done and infos[i].get("terminal_observation") is not None:
                terminal = infos[i]["terminal_observation"]
                # VecNormalize normalizes the terminal observation in the info too.
                stored_next[i] = terminal if vec_normalize is None else vec_normalize.unnormalize_obs(terminal)
        buffer.add(obs, stored_next, scale_actions(actions, low, high), rewards, dones, infos)
        obs = next_obs
    return buffer


def _raw(obs: np.ndarray, vec_normalize: VecNormalize | None) -> np.ndarray:
    """What the env returned, before any ``VecNormalize`` (its last original observations)."""
    return obs if vec_normalize is None else cast(np.ndarray, vec_normalize.get_original_obs())


def dataset_to_buffer(dataset: Mapping[str, np.ndarray], env: VecEnv) -> MultiAgentReplayBuffer:
    """
    A recorded dataset of joint transitions as a demonstration buffer.

    :param dataset: arrays ``observations`` and ``next_observations`` ``(T, n_agents, obs_dim)``, ``actions``
        ``(T, n_agents, act_dim)`` in the env's units, ``rewards`` ``(T, n_agents)``, ``dones`` ``(T,)`` (1 for
        terminal transitions; timeouts are 0) and optionally ``timeouts`` ``(T,)``
    :param env: the stacked VecEnv whose spaces the transitions must fit
    :return: a buffer holding exactly the dataset's transitions
    """
    missing = [key for key in DATASET_KEYS if key not in dataset]
    if missing:
        raise ValueError(f"The demonstration dataset lacks {missing}; it needs {list(DATASET_KEYS)}.")
    observation_space, action_space = cast(spaces.Box, env.observation_space), cast(spaces.Box, env.action_space)
    n_agents, obs_dim = observation_space.shape
    act_dim = action_space.shape[1]
    size = len(dataset["observations"])
    shapes = {
        "observations": (size, n_agents, obs_dim),
        "next_observations": (size, n_agents, obs_dim),
        "actions": (size, n_agents, act_dim),
        "rewards": (size, n_agents),
        "dones": (size,),
    }
    for key, shape in shapes.items():
        if np.shape(dataset[key]) != shape:
            raise ValueError(f"dataset[{key!r}] has shape {np.shape(dataset[key])}, expected {shape}.")
    if size < 1:
        raise ValueError("The demonstration dataset is empty.")
    low, high = action_space.low, action_space.high
    actions = np.asarray(dataset["actions"], dtype=np.float64)
    if not np.all(np.isfinite(actions)) or np.any(actions < low) or np.any(actions > high):
        raise ValueError("The dataset's actions must be finite and inside the env's action space.")
    buffer = MultiAgentReplayBuffer(size, env.observation_space, env.action_space, device="cpu", n_envs=1)
    timeouts = np.asarray(dataset.get("timeouts", np.zeros(size)), dtype=bool)
    for t in range(size):
        info: dict[str, Any] = {"agent_rewards": np.asarray(dataset["rewards"][t], dtype=np.float32)}
        if timeouts[t]:
            info["TimeLimit.truncated"] = True
        buffer.add(
            np.asarray(dataset["observations"][t])[None],
            np.asarray(dataset["next_observations"][t])[None],
            scale_actions(actions[t], low, high)[None],
            np.zeros(1),
            np.asarray([dataset["dones"][t] or timeouts[t]], dtype=np.float32),
            [info],
        )
    return buffer


def copy_demonstrations(demonstrations: MultiAgentReplayBuffer, replay_buffer: MultiAgentReplayBuffer) -> None:
    """
    Add every demonstration transition to a replay buffer (at the max priority with PER). The replay
    buffer stores rows of ``n_envs`` transitions: the demonstrations fill whole rows, the last one completed
    with the first demonstrations again.

    :param demonstrations: the demonstration buffer
    :param replay_buffer: the algorithm's replay buffer (any number of env copies)
    """
    size = demonstrations.buffer_size if demonstrations.full else demonstrations.pos
    # Every stored transition as (row, env copy) keys of the demonstration buffer.
    keys = [(pos, env) for pos in range(size) for env in range(demonstrations.n_envs)]
    width = replay_buffer.n_envs
    keys += keys[: -len(keys) % width]
    for start in range(0, len(keys), width):
        rows, envs = map(np.array, zip(*keys[start : start + width]))
        infos = [
            {
                "agent_rewards": demonstrations.rewards[row, env],
                "TimeLimit.truncated": bool(demonstrations.timeouts[row, env]),
            }
            for row, env in zip(rows, envs)
        ]
        replay_buffer.add(
            demonstrations.observations[rows, envs],
            demonstrations.next_observations[rows, envs],
            demonstrations.actions[rows, envs],
            np.zeros(width),
            demonstrations.dones[rows, envs],
            infos,
        )
