"""Episode metrics of the paper's section 2.4 and their aggregation over episodes."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

__all__ = ["END_CAUSES", "EpisodeMetricsTracker", "aggregate_metrics"]

#: Possible values of ``episode_metrics["end_cause"]``.
END_CAUSES = ("success", "collision", "out_of_bounds", "timeout")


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

    def update(self, in_formation: bool, leader_step_length: float, mean_sq_control: float) -> None:
        """Record one step.

        :param in_formation: every follower within tolerance of the formation distance after the step.
        :param leader_step_length: distance the leader flew this step, m.
        :param mean_sq_control: mean over agents and action components of the squared (clipped,
            normalized) action.
        """
        self.steps += 1
        self.formation_steps += int(in_formation)
        self.leader_path += leader_step_length
        self.control_energy += mean_sq_control

    def result(self, end_cause: str) -> dict[str, float | str]:
        """The episode's metrics.

        MCR: 1 if the leader reached the target. OAR: 1 if no collision happened (leaving the
        airspace is a boundary failure, not a collision). FKR: fraction of steps with every follower
        within tolerance. FT: steps. FD: leader path length in m. EP: ``dt * sum_t mean(a_t^2)``.

        :param end_cause: one of :data:`END_CAUSES`.
        """
        if end_cause not in END_CAUSES:
            raise ValueError(f"end_cause must be one of {END_CAUSES}, got {end_cause!r}")
        return {
            "MCR": float(end_cause == "success"),
            "OAR": float(end_cause != "collision"),
            "FKR": self.formation_steps / max(self.steps, 1),
            "FT": float(self.steps),
            "FD": self.leader_path,
            "EP": self.dt * self.control_energy,
            "end_cause": end_cause,
        }


def aggregate_metrics(episodes: Iterable[Mapping[str, float | str]]) -> dict[str, float]:
    """Aggregate episode metrics the way the paper's tables do.

    MCR, OAR and FKR become percentages over all episodes (``*_std`` their standard deviation in
    points); FT, FD and EP are means and standard deviations over the successful episodes only, so
    an early crash cannot look efficient (NaN when no episode succeeded).

    :param episodes: ``episode_metrics`` dicts, as found in the final ``info``.
    :return: keys MCR, MCR_std, OAR, OAR_std, FKR, FKR_std, FT, FT_std, FD, FD_std, EP, EP_std,
        n_episodes, n_success.
    """
    episodes = list(episodes)
    if not episodes:
        raise ValueError("aggregate_metrics needs at least one episode's metrics")
    out: dict[str, float] = {"n_episodes": float(len(episodes))}
    for key in ("MCR", "OAR", "FKR"):
        values = 100.0 * np.array([float(e[key]) for e in episodes])
        out[key], out[f"{key}_std"] = float(values.mean()), float(values.std())
    successes = [e for e in episodes if float(e["MCR"]) > 0.5]
    out["n_success"] = float(len(successes))
    for key in ("FT", "FD", "EP"):
        values = np.array([float(e[key]) for e in successes])
        out[key] = float(values.mean()) if values.size else float("nan")
        out[f"{key}_std"] = float(values.std()) if values.size else float("nan")
    return out
