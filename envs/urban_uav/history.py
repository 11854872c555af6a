"""A cheap record of one episode, enough to plot or animate it afterwards."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from urban_uav.city import Airspace, City

__all__ = ["EpisodeHistory"]


@dataclass
class EpisodeHistory:
    """Positions per step plus the episode's fixed geometry (one array copy per step).

    :param airspace: the flyable box.
    :param city: the buildings.
    :param target: the inspection target, shape (3,).
    :param target_radius: arrival radius.
    :param formation_distance: desired follower-leader distance.
    :param dt: time step.
    :param agents: agent names, row order of the positions.
    """

    airspace: Airspace
    city: City
    target: np.ndarray
    target_radius: float
    formation_distance: float
    dt: float
    agents: list[str]
    positions: list[np.ndarray] = field(default_factory=list)
    end_cause: str | None = None

    def record(self, pos: np.ndarray) -> None:
        """Append the swarm's positions after a reset or a step.

        :param pos: shape (N, 3); copied.
        """
        self.positions.append(pos.copy())

    def positions_array(self) -> np.ndarray:
        """All recorded positions, shape (T + 1, N, 3) (row 0 the start)."""
        return np.stack(self.positions)

    def follower_leader_distances(self) -> np.ndarray:
        """Distance of every follower to the leader per recorded step, shape (T + 1, N - 1)."""
        p = self.positions_array()
        return np.linalg.norm(p[:, 1:] - p[:, :1], axis=-1)
