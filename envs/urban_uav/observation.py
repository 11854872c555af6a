"""Layout of the per-agent observation vector (shared by the env and the scripted planner)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from urban_uav.dynamics import UAVLimits

if TYPE_CHECKING:
    from urban_uav.config import EnvConfig

__all__ = ["NEIGHBOR_FEATURES", "ObservationLayout"]

#: Features per neighbour slot: relative position (3), relative velocity (3), mask (1).
NEIGHBOR_FEATURES = 7


@dataclass(frozen=True)
class ObservationLayout:
    """Index map of an agent's observation; every entry lies in [-1, 1].

    Relative vectors are expressed in the agent's heading frame (x forward, y left, z up) and
    divided by ``pos_scale`` (the larger side of the area; task v0), or, with the env's
    ``relative_scale=L`` (task v1), mapped to ``v / (|v| + L)`` and their distances to ``d / (d + L)``:
    the direction is kept, the length saturates below 1, and metres near the UAV get ``1 / L`` of
    the input range each instead of ``1 / pos_scale`` (see :meth:`squash_relative`). Relative
    velocities are divided by ``2 v_max``.

    ====================  =====================================================================
    ``own`` (7)           position normalized to the airspace box (3: 2 (p - low)/(high - low) - 1),
                          speed (2 v / v_max - 1), sin psi, cos psi, pitch / theta_max
    ``ref`` (11)          reference vector (3) and distance (1): the target for the leader, the
                          leader for a follower; the follower's formation-slot vector (3) and
                          distance (1) (zeros for the leader); the reference's relative velocity
                          (3): the leader's for a follower, the followers' mean for the leader
    ``neighbors`` (7 K)   K = ``max_neighbors`` slots, nearest first: relative position (3),
                          relative velocity (3), mask (1 = present), zero-padded
    ``rays`` (R)          range-sensor readings / ray range, in [0, 1] (1 = nothing within range)
    ``walls`` (6)         distances to x_min, x_max, y_min, y_max, floor, ceiling divided by the
                          extent of that axis
    ``role`` (1)          1 for the leader, -1 for a follower
    ``formation`` (0|1)   with ``formation_error``: a follower's signed formation error
                          ``(d - d_form) / d_form`` to the leader over 3 (so 1 at 3 d_form too far),
                          the followers' mean for the leader; absent otherwise (task v0-v3's defaults)
    ====================  =====================================================================

    :param max_neighbors: neighbour slots K.
    :param n_rays: sensor rays R.
    :param formation_error: add the ``formation`` column.
    """

    max_neighbors: int
    n_rays: int
    formation_error: bool = False

    if TYPE_CHECKING:  # set in __post_init__; at runtime they are plain attributes, not dataclass fields
        own: slice = field(init=False)
        ref: slice = field(init=False)
        neighbors: slice = field(init=False)
        rays: slice = field(init=False)
        walls: slice = field(init=False)
        role: slice = field(init=False)
        formation: slice = field(init=False)
        obs_dim: int = field(init=False)
        relative_vectors: npt.NDArray[np.int_] = field(init=False)
        relative_distances: npt.NDArray[np.int_] = field(init=False)

    def __post_init__(self) -> None:
        # Plain attributes, not properties: the env slices with them every step.
        set_ = object.__setattr__
        k, r = NEIGHBOR_FEATURES * self.max_neighbors, self.n_rays
        set_(self, "own", slice(0, 7))
        set_(self, "ref", slice(7, 18))
        set_(self, "neighbors", slice(18, 18 + k))
        set_(self, "rays", slice(18 + k, 18 + k + r))
        set_(self, "walls", slice(18 + k + r, 24 + k + r))
        set_(self, "role", slice(24 + k + r, 25 + k + r))
        extra = int(self.formation_error)
        set_(self, "formation", slice(25 + k + r, 25 + k + r + extra))
        set_(self, "obs_dim", 25 + k + r + extra)
        # Relative position vectors (reference, slot, then each neighbour) and the two distances.
        nb_pos = 18 + NEIGHBOR_FEATURES * np.arange(self.max_neighbors)[:, None] + np.arange(3)
        set_(self, "relative_vectors", np.concatenate(([[7, 8, 9], [11, 12, 13]], nb_pos)))
        set_(self, "relative_distances", np.array([10, 14]))

    @staticmethod
    def for_config(cfg: EnvConfig) -> ObservationLayout:
        """The layout of an env with these settings.

        :param cfg: the env settings.
        """
        rays = cfg.n_ray_azimuths * len(cfg.ray_elevations)
        return ObservationLayout(cfg.max_neighbors, rays, cfg.formation_error_observation)

    def normalization(self, cfg: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
        """Affine map from raw features (m, m/s, rad) to the observation: ``obs = raw * scale + offset``.

        The env applies it (then clips to [-1, 1]); the scripted planner inverts it.

        :param cfg: the env settings.
        :return: (scale, offset), each of shape (obs_dim,).
        """
        assert isinstance(cfg.limits, UAVLimits)  # EnvConfig.__post_init__ coerces it
        low = np.array([0.0, 0.0, cfg.altitude_range[0]])
        span = np.array([cfg.area_size[0], cfg.area_size[1], cfg.altitude_range[1]]) - low
        pos_scale, vel_scale = float(max(cfg.area_size)), 2.0 * cfg.limits.v_max
        scale, offset = np.ones(self.obs_dim), np.zeros(self.obs_dim)
        scale[0:3], offset[0:3] = 2.0 / span, -1.0 - 2.0 * low / span
        scale[3], offset[3] = 2.0 / cfg.limits.v_max, -1.0
        scale[6] = 1.0 / cfg.limits.theta_max
        ref = np.arange(self.ref.start, self.ref.stop)
        scale[ref[:8]] = 1.0 / pos_scale
        scale[ref[8:]] = 1.0 / vel_scale
        nb = scale[self.neighbors].reshape(self.max_neighbors, NEIGHBOR_FEATURES)
        nb[:, 0:3] = 1.0 / pos_scale
        nb[:, 3:6] = 1.0 / vel_scale
        scale[self.neighbors] = nb.ravel()
        scale[self.rays] = 1.0 / cfg.ray_range
        scale[self.walls] = 1.0 / np.repeat(span, 2)
        scale[self.formation] = 1.0 / 3.0  # the raw column is (d - d_form) / d_form
        if cfg.relative_scale is not None:  # metres in; squash_relative maps them
            scale[self.relative_vectors.ravel()] = 1.0
            scale[self.relative_distances] = 1.0
        return scale, offset

    def squash_relative(self, obs: np.ndarray, length: float) -> None:
        """In place: relative vectors ``v`` (m) to ``v / (|v| + length)``, distances ``d`` to ``d / (d + length)``.

        :param obs: stacked observations in metres at those columns, shape (M, obs_dim).
        :param length: the distance mapped to 0.5, m.
        """
        vec, dist = self.relative_vectors, self.relative_distances
        v = obs[:, vec]
        obs[:, vec] = v / (np.sqrt(np.einsum("mgk,mgk->mg", v, v)) + length)[..., None]
        obs[:, dist] = obs[:, dist] / (obs[:, dist] + length)

    def expand_relative(self, obs: np.ndarray, length: float) -> None:
        """In place: the inverse of :meth:`squash_relative` (observations back to metres).

        :param obs: stacked observations, shape (M, obs_dim).
        :param length: the ``length`` they were squashed with.
        """
        vec, dist = self.relative_vectors, self.relative_distances
        u = obs[:, vec]
        norm = np.sqrt(np.einsum("mgk,mgk->mg", u, u))
        obs[:, vec] = u * (length / np.maximum(1.0 - norm, 1e-9))[..., None]
        obs[:, dist] = length * obs[:, dist] / np.maximum(1.0 - obs[:, dist], 1e-9)
