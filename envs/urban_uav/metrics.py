"""Episode metrics of the paper's section 2.4 and their aggregation over episodes."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

__all__ = ["END_CAUSES", "END_DETAILS", "FKR_MIN_LEADER_SPEED", "EpisodeMetricsTracker", "aggregate_metrics"]

#: Possible values of ``episode_metrics["end_cause"]``.
END_CAUSES = ("success", "collision", "out_of_bounds", "timeout")
#: ``end_detail`` values per end cause: what was hit (a building, another UAV) or which side of the
#: airspace was left (the floor, the ceiling, a side wall); ``""`` for a success or a timeout.
END_DETAILS = {
    "success": ("",),
    "collision": ("building", "uav"),
    "out_of_bounds": ("floor", "ceiling", "wall"),
    "timeout": ("",),
}
#: A step counts for FKR only while the leader flies at least this fast (m/s): a formation that never
#: moves is not kept, it is parked.
FKR_MIN_LEADER_SPEED = 2.0


class EpisodeMetricsTracker:
    """Accumulates one episode's metrics step by step (a few float additions per step).

    :param dt: the env time step, used by the energy proxy.
    """

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.reset()

    def reset(self) -> None:
        """Start a new episode."""
        self.steps = 0
        self.formation_steps = 0
        self.leader_path = 0.0
        self.control_energy = 0.0

    def update(
        self, in_formation: bool, leader_speed: float, leader_step_length: float, mean_sq_control: float
    ) -> None:
        """Record one step.

        :param in_formation: every follower within tolerance of the formation distance after the step.
        :param leader_speed: the leader's speed after the step, m/s (FKR counts the step only at
            :data:`FKR_MIN_LEADER_SPEED` or faster).
        :param leader_step_length: distance the leader flew this step, m.
        :param mean_sq_control: mean over agents and action components of the squared (clipped,
            normalized) action.
        """
        self.steps += 1
        self.formation_steps += int(in_formation and leader_speed >= FKR_MIN_LEADER_SPEED)
        self.leader_path += leader_step_length
        self.control_energy += mean_sq_control

    def result(self, end_cause: str, end_detail: str = "", end_agents: Sequence[str] = ()) -> dict[str, float | str]:
        """The episode's metrics.

        MCR: 1 if the leader reached the target. OAR: 1 if the episode had no collision (building,
        UAV) and no airspace exit (floor, ceiling, wall). BVR: 1 if it ended by an airspace exit.
        FKR: fraction of all steps with the leader at :data:`FKR_MIN_LEADER_SPEED` or faster and every
        follower within tolerance (a hover scores 0). FT: steps. FD: leader path length in m. EP:
        ``dt * sum_t mean(a_t^2)``.

        :param end_cause: one of :data:`END_CAUSES`.
        :param end_detail: one of ``END_DETAILS[end_cause]`` (the first one when omitted).
        :param end_agents: the agents whose collision or airspace exit ended the episode (none for a success
            or a timeout); stored space-separated as ``end_agents``.
        """
        if end_cause not in END_CAUSES:
            raise ValueError(f"end_cause must be one of {END_CAUSES}, got {end_cause!r}")
        details = END_DETAILS[end_cause]
        end_detail = end_detail or details[0]
        if end_detail not in details:
            raise ValueError(f"end_detail of a {end_cause!r} end must be one of {details}, got {end_detail!r}")
        failure = end_cause in ("collision", "out_of_bounds")
        if failure != bool(end_agents):
            raise ValueError(
                f"end_agents names the agents that failed: needed for a {end_cause!r} end exactly when it is a "
                f"collision or an airspace exit, got {list(end_agents)}"
            )
        return {
            "MCR": float(end_cause == "success"),
            "OAR": float(end_cause not in ("collision", "out_of_bounds")),
            "BVR": float(end_cause == "out_of_bounds"),
            "FKR": self.formation_steps / max(self.steps, 1),
            "FT": float(self.steps),
            "FD": self.leader_path,
            "EP": self.dt * self.control_energy,
            "end_cause": end_cause,
            "end_detail": end_detail,
            "end_agents": " ".join(end_agents),
        }


def aggregate_metrics(episodes: Iterable[Mapping[str, float | str]]) -> dict[str, float]:
    """Aggregate episode metrics the way the paper's tables do.

    MCR, OAR, BVR and FKR become percentages over all episodes (``*_std`` their standard deviation in
    points; an episode without a ``BVR`` entry, e.g. a row written before it existed, counts from its
    ``end_cause``); FT, FD and EP are means and standard deviations over the successful episodes only, so
    an early crash cannot look efficient (NaN when no episode succeeded).

    :param episodes: ``episode_metrics`` dicts, as found in the final ``info``.
    :return: keys MCR, MCR_std, OAR, OAR_std, BVR, BVR_std, FKR, FKR_std, FT, FT_std, FD, FD_std, EP, EP_std,
        n_episodes, n_success.
    """
    episodes = list(episodes)
    if not episodes:
        raise ValueError("aggregate_metrics needs at least one episode's metrics")
    out: dict[str, float] = {"n_episodes": float(len(episodes))}
    for key in ("MCR", "OAR", "BVR", "FKR"):
        if key == "BVR":
            values = [e["BVR"] if "BVR" in e else e.get("end_cause") == "out_of_bounds" for e in episodes]
        else:
            values = [e[key] for e in episodes]
        percent = 100.0 * np.array([float(v) for v in values])
        out[key], out[f"{key}_std"] = float(percent.mean()), float(percent.std())
    successes = [e for e in episodes if float(e["MCR"]) > 0.5]
    out["n_success"] = float(len(successes))
    for key in ("FT", "FD", "EP"):
        success_values = np.array([float(e[key]) for e in successes])
        out[key] = float(success_values.mean()) if success_values.size else float("nan")
        out[f"{key}_std"] = float(success_values.std()) if success_values.size else float("nan")
    return out
