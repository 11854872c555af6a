"""Playing seeded episodes with any trained agent (or the scripted planner), their metrics and end causes, and
the text summaries every script prints. rl_zoo3's ``enjoy`` plays unseeded episodes and reports rewards; here
every algorithm plays the same seeded episodes and reports the paper's metrics.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from pettingzoo.utils.env import ParallelEnv
from tqdm import tqdm

from pemaddpg_zoo.registry import AlgoSpec
from sb3_pemaddpg import ParallelEnvToGymEnv
from sb3_pemaddpg.common.agents_as_envs import AgentsVecEnv
from urban_uav.metrics import END_CAUSES, END_DETAILS

#: The paper's six evaluation metrics, in its column order.
METRIC_KEYS = ("MCR", "OAR", "FKR", "FT", "FD", "EP")
#: Metrics averaged over successful episodes only, so a run without success has no value for them.
SUCCESS_ONLY = ("FT", "FD", "EP")
#: Episode counts by end: ``end_<cause>`` for every ``urban_uav`` end cause, then ``end_<detail>`` for what
#: was hit (building, uav) or which side of the airspace was left (floor, ceiling, wall).
END_COUNT_KEYS = tuple(f"end_{cause}" for cause in END_CAUSES) + tuple(
    f"end_{detail}" for details in END_DETAILS.values() for detail in details if detail
)
#: Columns of ``episodes.csv``: per-episode metrics as the env reports them (MCR and OAR 0/1, FKR a fraction).
EPISODE_COLUMNS = (
    "episode",
    "timesteps",
    "team_reward",
    "is_success",
    *METRIC_KEYS,
    "end_cause",
    "end_detail",
    "end_agents",
    "wall_time_s",
)
#: Columns of ``eval_metrics.csv``: :func:`summarize_episodes` of the evaluation's episodes (MCR, OAR, BVR,
#: FKR in %; FT, FD, EP means over the successful episodes, NaN when none succeeded; end counts).
EVAL_METRICS_COLUMNS = (
    "timesteps",
    "mean_reward",
    "std_reward",
    *METRIC_KEYS,
    "BVR",
    "n_episodes",
    "n_success",
    *END_COUNT_KEYS,
)


def _episode_record(seed: int, agents: Sequence[str], returns: np.ndarray, length: int, info: dict) -> dict[str, Any]:
    metrics = info.get("episode_metrics", {})
    record: dict[str, Any] = {
        "seed": seed,
        "team_reward": float(np.mean(returns)),
        "is_success": bool(info.get("is_success", False)),
        "length": length,
    }
    for key in METRIC_KEYS:
        record[key] = float(metrics[key]) if key in metrics else float("nan")
    record["end_cause"] = str(metrics.get("end_cause", ""))
    record["end_detail"] = str(metrics.get("end_detail", ""))
    record["end_agents"] = str(metrics.get("end_agents", ""))
    record.update({f"return_{agent}": float(value) for agent, value in zip(agents, returns)})
    return record


def play_episodes(
    agent: Any,
    env_fn: Callable[[], ParallelEnv],
    seeds: Sequence[int],
    spec: AlgoSpec | None = None,
    deterministic: bool = True,
    on_episode_end: Callable[[int, dict[str, Any], Any], None] | None = None,
    progress: bool = False,
    description: str = "episodes",
) -> list[dict[str, Any]]:
    """
    Play one episode per seed on a fresh env, each reset with its seed.

    :param agent: anything with SB3's ``predict``: a stacked model (PE-MADDPG, MADDPG), an agents-as-envs
        model (DDPG, MAPPO: give its ``spec``) or ``urban_uav.ScriptedPlanner``
    :param env_fn: builds the PettingZoo parallel env
    :param seeds: the episode seeds (e.g. a block of :data:`pemaddpg_zoo.seeds.SEED_SPLITS`)
    :param spec: the algorithm's registry entry (``None``: stacked observations, as the scripted planner reads)
    :param deterministic: deterministic actions
    :param on_episode_end: called as ``f(index, record, history)`` after each episode, ``history`` the env's
        ``EpisodeHistory`` of it (``None`` when the env keeps none), e.g. to render it
    :param progress: show a tqdm progress bar over the episodes (on stderr); the episodes played are the same
    :param description: the progress bar's label
    :return: one record per episode: seed, team_reward (mean of the agents' returns), is_success, length,
        MCR, OAR, FKR, FT, FD, EP (NaN when the env reports no ``episode_metrics``), end_cause, end_detail,
        end_agents (space-separated), and ``return_<agent>`` for every agent
    """
    if spec is not None and spec.env_kind == "agents":
        # The agents-as-envs VecEnv itself builds each agent's observation, as in training.
        vec_env = AgentsVecEnv([env_fn], agent_id=spec.agent_id, global_state=spec.global_state)
        stacked_env = vec_env.envs[0]
    else:
        vec_env = None
        stacked_env = ParallelEnvToGymEnv(env_fn())
    agents = stacked_env.possible_agents
    records = []
    bar = tqdm(seeds, desc=description, unit="episode", disable=not progress, dynamic_ncols=True)
    try:
        for index, seed in enumerate(bar):
            returns = np.zeros(len(agents))
            if vec_env is not None:
                vec_env.seed(int(seed))
                obs = vec_env.reset()
            else:
                obs, _ = stacked_env.reset(seed=int(seed))
            # Held before the last step: the agents-as-envs VecEnv resets (a new history) when the episode ends.
            history = getattr(stacked_env.parallel_env.unwrapped, "history", None)
            length, done = 0, False
            while not done:
                action, _ = agent.predict(obs, deterministic=deterministic)
                if vec_env is not None:
                    obs, rewards, dones, infos = vec_env.step(action)
                    returns += rewards
                    done, info = bool(dones[0]), infos[0]
                else:
                    obs, _, terminated, truncated, info = stacked_env.step(action)
                    returns += info["agent_rewards"]
                    done = terminated or truncated
                length += 1
            record = _episode_record(int(seed), agents, returns, length, info)
            records.append(record)
            if on_episode_end is not None:
                on_episode_end(index, record, history)
    finally:
        bar.close()
        (vec_env or stacked_env).close()
    return records


def summarize_episodes(episode_metrics: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """
    ``urban_uav.aggregate_metrics`` (MCR, OAR, BVR, FKR in %; FT, FD, EP over the successful episodes) plus
    the episode counts by end (:data:`END_COUNT_KEYS`) and, per agent that failed in any of them, the episodes
    its collision or airspace exit ended (``failed_<agent>``), so that a summary shows why episodes ended.

    :param episode_metrics: the episodes' ``episode_metrics`` (or :func:`play_episodes` records)
    :return: the aggregate
    """
    from urban_uav import aggregate_metrics

    return {**aggregate_metrics(episode_metrics), **end_counts(episode_metrics), **failures_by_agent(episode_metrics)}


def end_counts(episodes: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """How many episodes ended by each cause and detail (keys :data:`END_COUNT_KEYS`).

    :param episodes: ``episode_metrics`` dicts or evaluation records (``end_cause``, ``end_detail``).
    """
    counts = dict.fromkeys(END_COUNT_KEYS, 0.0)
    for episode in episodes:
        for value in (episode.get("end_cause"), episode.get("end_detail")):
            if value and f"end_{value}" in counts:
                counts[f"end_{value}"] += 1.0
    return counts


def failures_by_agent(episode_metrics: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """``failed_<agent>``: in how many episodes each agent collided or left the airspace (an episode with a UAV
    collision counts for both UAVs), from their ``end_agents``; only agents that failed appear, by name."""
    counts: dict[str, float] = {}
    for episode in episode_metrics:
        for agent in str(episode.get("end_agents", "")).split():
            counts[f"failed_{agent}"] = counts.get(f"failed_{agent}", 0.0) + 1.0
    return dict(sorted(counts.items()))


def aggregate(records: Sequence[dict[str, Any]]) -> dict[str, float]:
    """
    :func:`summarize_episodes` of :func:`play_episodes` records plus the team reward's mean and std; the
    metrics are NaN when the env reports none (non-urban envs).
    """
    rewards = np.array([r["team_reward"] for r in records], dtype=float)
    out = {"mean_reward": float(rewards.mean()), "std_reward": float(rewards.std())}
    with_metrics = [r for r in records if not np.isnan(r["MCR"])]
    if with_metrics:
        out.update(summarize_episodes(with_metrics))
    else:
        out.update({key: float("nan") for key in METRIC_KEYS})
        out.update(n_episodes=float(len(records)), n_success=float("nan"))
    return out


def format_end_causes(agg: Mapping[str, float]) -> str:
    """The end counts of an aggregate on one line, e.g. ``success 3, timeout 1, collision 2 (building 2, uav
    0), out_of_bounds 4 (floor 3, ceiling 0, wall 1); failed: leader 4, follower_1 2`` (who failed, when the
    episodes name it); ``""`` when it has none."""
    if not all(key in agg for key in END_COUNT_KEYS):
        return ""
    parts = []
    for cause in END_CAUSES:
        text = f"{cause} {int(agg[f'end_{cause}'])}"
        details = [detail for detail in END_DETAILS[cause] if detail]
        if details:
            text += " (" + ", ".join(f"{detail} {int(agg[f'end_{detail}'])}" for detail in details) + ")"
        parts.append(text)
    failed = [f"{key.removeprefix('failed_')} {int(value)}" for key, value in agg.items() if key.startswith("failed_")]
    return ", ".join(parts) + ("; failed: " + ", ".join(failed) if failed else "")


def paired_differences(
    records: Sequence[Mapping[str, Any]], reference: Sequence[Mapping[str, Any]]
) -> dict[str, float]:
    """FT, FD and EP of ``records`` against ``reference`` (e.g. the scripted planner's) on the seeds where both
    succeeded: paired, so that a policy that solves only the easy seeds cannot look faster.

    :param records: evaluation episodes with ``seed``, ``MCR`` and the metrics.
    :param reference: the reference's episodes, matched by seed.
    :return: ``n_common`` (seeds where both succeeded), and for each of FT, FD, EP ``d<key>`` (mean of
        records - reference), ``d<key>_std`` and ``<key>_ref`` (the reference's mean on those seeds); NaN
        without a common success.
    """
    succeeded = {int(r["seed"]): r for r in reference if float(r["MCR"]) > 0.5}
    pairs = [(r, succeeded[int(r["seed"])]) for r in records if float(r["MCR"]) > 0.5 and int(r["seed"]) in succeeded]
    out: dict[str, float] = {"n_common": float(len(pairs))}
    for key in SUCCESS_ONLY:
        diff = np.array([float(a[key]) - float(b[key]) for a, b in pairs])
        ref = np.array([float(b[key]) for _, b in pairs])
        out[f"d{key}"] = float(diff.mean()) if pairs else math.nan
        out[f"d{key}_std"] = float(diff.std()) if pairs else math.nan
        out[f"{key}_ref"] = float(ref.mean()) if pairs else math.nan
    return out


def format_paired(paired: Mapping[str, float], reference: str = "the planner") -> str:
    """:func:`paired_differences` as one line."""
    n = int(paired["n_common"])
    if n == 0:
        return f"paired vs {reference}: no seed where both succeeded"
    cells = [f"d{key} {paired[f'd{key}']:+.2f} (vs {paired[f'{key}_ref']:.2f})" for key in SUCCESS_ONLY]
    return f"paired vs {reference} on the {n} seeds where both succeeded (mean difference): " + ", ".join(cells)


def format_metrics(agg: dict[str, float]) -> str:
    """The paper-style table of an aggregate: MCR, OAR (BVR beside it), FKR in %, FT, FD, EP over successful
    episodes, and the end causes."""

    def cell(key: str, unit: str = "") -> str:
        std = agg.get(f"{key}_std")
        value = agg[key]
        return f"{value:.2f}{unit}" + (f" +- {std:.2f}" if std is not None and not np.isnan(std) else "")

    rows = [
        ("MCR (mission completion rate, %)", cell("MCR")),
        ("OAR (obstacle avoidance rate, %)", cell("OAR")),
        *([("BVR (boundary violation rate, %)", cell("BVR"))] if "BVR" in agg else []),
        ("FKR (formation keeping rate, %)", cell("FKR")),
        ("FT  (flight time, steps; successful episodes)", cell("FT")),
        ("FD  (flight distance, m; successful episodes)", cell("FD")),
        ("EP  (energy proxy; successful episodes)", cell("EP")),
        ("team reward (mean of the agents' returns)", cell("mean_reward")),
    ]
    ends = format_end_causes(agg)
    if ends:
        rows.append(("end causes (episodes)", ends))
    n_success = agg.get("n_success", float("nan"))
    header = f"{int(agg.get('n_episodes', 0))} episodes"
    if not np.isnan(n_success):
        header += f", {int(n_success)} successful"
    width = max(len(name) for name, _ in rows)
    return "\n".join([header] + [f"  {name:<{width}}  {value}" for name, value in rows])
