"""The city: seeded layout generation, the free-path check, and the geometric queries.

Buildings are axis-aligned boxes standing on the ground (z = 0), stored as two arrays
``box_min`` / ``box_max`` of shape (B, 3). All queries are vectorized over UAVs and boxes;
the expensive ones (ray casting, segment tests) first keep only the (UAV, box) pairs that can
interact at all, which is usually a handful, so their cost follows the pairs near a UAV and not
N x B.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Airspace",
    "City",
    "Scenario",
    "cast_rays",
    "closest_approach_sq",
    "free_path_exists",
    "generate_scenario",
    "point_box_distance",
    "ray_fan",
    "segment_hits_boxes",
]

_TINY = 1e-9


@dataclass(frozen=True)
class Airspace:
    """The flyable box: ``[0, size_x] x [0, size_y] x [z_min, z_max]`` in metres.

    :param size_x: east-west extent.
    :param size_y: north-south extent.
    :param z_min: airspace floor (below it a UAV has left the airspace).
    :param z_max: low-altitude ceiling.
    """

    size_x: float = 2000.0
    size_y: float = 2000.0
    z_min: float = 20.0
    z_max: float = 200.0

    @property
    def low(self) -> np.ndarray:
        return np.array([0.0, 0.0, self.z_min])

    @property
    def high(self) -> np.ndarray:
        return np.array([self.size_x, self.size_y, self.z_max])

    def wall_distances(self, pos: np.ndarray) -> np.ndarray:
        """Signed distances to the six walls (x_min, x_max, y_min, y_max, floor, ceiling).

        Negative once outside. Shape (N, 6).

        :param pos: positions, shape (N, 3).
        """
        low, high = self.low, self.high
        out = np.empty((pos.shape[0], 6))
        out[:, 0::2] = pos - low
        out[:, 1::2] = high - pos
        return out


@dataclass
class City:
    """Buildings as boxes from the ground up.

    :param box_min: lower corners, shape (B, 3) (z = 0).
    :param box_max: upper corners, shape (B, 3) (z = height).
    """

    box_min: np.ndarray
    box_max: np.ndarray

    @property
    def n_buildings(self) -> int:
        return int(self.box_min.shape[0])


@dataclass
class Scenario:
    """One episode's fixed geometry: the city, the leader's start and the target.

    :param city: the buildings.
    :param start: leader start position, shape (3,).
    :param heading: leader start heading (toward the target) in rad.
    :param target: inspection target, shape (3,).
    """

    city: City
    start: np.ndarray
    heading: float
    target: np.ndarray


def ray_fan(n_azimuths: int, elevations: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Azimuth and elevation of every ray of the sensor fan, azimuth-major order.

    Ray ``k`` has azimuth ``azimuths[k // n_el]`` and elevation ``elevations[k % n_el]``.

    :param n_azimuths: rays evenly spread over 360 deg, the first straight ahead.
    :param elevations: elevation angles in rad.
    :return: (azimuths (R,), elevations (R,)).
    """
    az = np.arange(n_azimuths) * (2.0 * np.pi / n_azimuths)
    el = np.asarray(elevations, dtype=float)
    return np.repeat(az, el.size), np.tile(el, n_azimuths)


def point_box_distance(points: np.ndarray, box_min: np.ndarray, box_max: np.ndarray) -> np.ndarray:
    """Euclidean distance from each point to each box surface (0 inside). Shape (N, B).

    :param points: shape (N, 3).
    :param box_min: shape (B, 3).
    :param box_max: shape (B, 3).
    """
    p = points[:, None, :]
    gap = np.maximum(np.maximum(box_min - p, p - box_max), 0.0)
    return np.sqrt(np.einsum("nbk,nbk->nb", gap, gap))


def _slab(
    origin: np.ndarray, inv_dir: np.ndarray, box_min: np.ndarray, box_max: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Slab test: entry and exit parameters of rays ``origin + t dir`` through boxes (broadcast)."""
    t1 = (box_min - origin) * inv_dir
    t2 = (box_max - origin) * inv_dir
    return np.minimum(t1, t2).max(axis=-1), np.maximum(t1, t2).min(axis=-1)


def _safe_inverse(direction: np.ndarray) -> np.ndarray:
    # A zero component would give 0 * inf = nan in the slab test; a huge finite inverse does not.
    return 1.0 / np.where(np.abs(direction) < _TINY, _TINY, direction)


def segment_hits_boxes(
    p0: np.ndarray, p1: np.ndarray, box_min: np.ndarray, box_max: np.ndarray, candidates: np.ndarray
) -> np.ndarray:
    """Whether each UAV's step segment ``p0 -> p1`` enters any box. Shape (N,) bool.

    :param p0: segment starts, shape (N, 3).
    :param p1: segment ends, shape (N, 3).
    :param box_min: shape (B, 3).
    :param box_max: shape (B, 3).
    :param candidates: (N, B) bool, pairs that may intersect (the others are skipped); pass the
        boxes within one segment length of ``p1``, since a segment lies inside that ball.
    """
    hit = np.zeros(p0.shape[0], dtype=bool)
    ia, ib = np.nonzero(candidates)
    if ia.size == 0:
        return hit
    t_in, t_out = _slab(p0[ia], _safe_inverse(p1[ia] - p0[ia]), box_min[ib], box_max[ib])
    pair_hit = (t_out >= t_in) & (t_out >= 0.0) & (t_in <= 1.0)
    hit[ia[pair_hit]] = True
    return hit


def cast_rays(
    origins: np.ndarray,
    directions: np.ndarray,
    box_min: np.ndarray,
    box_max: np.ndarray,
    candidates: np.ndarray,
    z_floor: float,
    z_ceiling: float,
    max_range: float,
) -> np.ndarray:
    """Range along every ray to the first building, the airspace floor or the ceiling.

    :param origins: ray origins (the UAVs), shape (N, 3).
    :param directions: unit ray directions, shape (N, R, 3).
    :param box_min: shape (B, 3).
    :param box_max: shape (B, 3).
    :param candidates: (N, B) bool, boxes within ``max_range`` of each UAV (others cannot be hit).
    :param z_floor: airspace floor altitude.
    :param z_ceiling: airspace ceiling altitude.
    :param max_range: sensor range; rays that hit nothing report it.
    :return: ranges in ``[0, max_range]``, shape (N, R).
    """
    inv = _safe_inverse(directions)
    dz = directions[..., 2]
    oz = origins[:, 2:3]
    # Floor and ceiling: only rays pointing at them; a UAV outside the slab sees range 0.
    t_plane = np.where(dz < 0.0, (z_floor - oz) * inv[..., 2], (z_ceiling - oz) * inv[..., 2])
    t_plane = np.where(np.abs(dz) < _TINY, max_range, np.maximum(t_plane, 0.0))
    ranges = np.minimum(t_plane, max_range)
    ia, ib = np.nonzero(candidates)
    if ia.size:
        t_in, t_out = _slab(origins[ia][:, None, :], inv[ia], box_min[ib][:, None, :], box_max[ib][:, None, :])
        t = np.where((t_out >= t_in) & (t_out >= 0.0), np.maximum(t_in, 0.0), max_range)
        np.minimum.at(ranges, ia, t)
    return ranges


def closest_approach_sq(p0: np.ndarray, rel1: np.ndarray) -> np.ndarray:
    """Squared minimum distance of every UAV pair during a step, both moving linearly. Shape (N, N).

    Both segments are traversed over the same ``dt``, so the relevant distance is that of the
    relative motion ``r(t) = r0 + t (r1 - r0)``, t in [0, 1]: two UAVs that cross each other
    between two steps are caught, two that cross the same point at different times are not.
    The diagonal is infinite.

    :param p0: positions at the step's start, shape (N, 3).
    :param rel1: ``rel1[i, j] = p1_j - p1_i`` at the step's end, shape (N, N, 3).
    """
    rel0 = p0[None, :, :] - p0[:, None, :]
    d_rel = rel1 - rel0
    t_star = -np.einsum("ijk,ijk->ij", rel0, d_rel) / (np.einsum("ijk,ijk->ij", d_rel, d_rel) + 1e-12)
    t_star = np.minimum(np.maximum(t_star, 0.0), 1.0)
    closest = rel0 + t_star[..., None] * d_rel
    approach = np.einsum("ijk,ijk->ij", closest, closest)
    np.fill_diagonal(approach, np.inf)
    return approach


def _rect_disk_overlap(lo: np.ndarray, hi: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> bool:
    """Whether the rectangle [lo, hi] (2-D) comes within ``radii`` of any of ``centers``."""
    gap = np.maximum(np.maximum(lo - centers, centers - hi), 0.0)
    return bool(np.any(np.einsum("ij,ij->i", gap, gap) < radii**2))


def _rects_closer(lo: np.ndarray, hi: np.ndarray, others_lo: np.ndarray, others_hi: np.ndarray, gap: float) -> bool:
    """Whether rectangle [lo, hi] comes closer than ``gap`` to (or overlaps) any of the others (2-D)."""
    if others_lo.shape[0] == 0:
        return False
    sep = np.maximum(np.maximum(others_lo - hi, lo - others_hi), 0.0)
    return bool(np.any(np.einsum("ij,ij->i", sep, sep) < gap**2) or np.any(np.all(sep == 0.0, axis=1)))


def free_path_exists(
    city: City,
    airspace: Airspace,
    start: np.ndarray,
    goal: np.ndarray,
    clearance: float,
    cell: float = 40.0,
) -> bool:
    """Whether a horizontal path links ``start`` and ``goal`` keeping ``clearance`` from every building.

    Every building counts as an obstacle, even one low enough to overfly, so the answer holds at
    any altitude. A coarse grid of ``cell`` metres is flood-filled with vectorized dilations
    (8-connected), which costs about a millisecond per check.

    :param city: the buildings.
    :param airspace: the flyable box.
    :param start: start point (x, y, ...).
    :param goal: goal point (x, y, ...).
    :param clearance: minimum distance kept from building walls.
    :param cell: grid resolution in metres.
    """
    xs = np.arange(cell / 2, airspace.size_x, cell)
    ys = np.arange(cell / 2, airspace.size_y, cell)
    free = np.ones((xs.size, ys.size), dtype=bool)
    for lo, hi in zip(city.box_min[:, :2], city.box_max[:, :2]):
        gx = np.maximum(np.maximum(lo[0] - xs, xs - hi[0]), 0.0)
        gy = np.maximum(np.maximum(lo[1] - ys, ys - hi[1]), 0.0)
        free &= (gx[:, None] ** 2 + gy[None, :] ** 2) >= clearance**2

    def cell_of(p: np.ndarray) -> tuple[int, int]:
        return (
            int(np.clip(p[0] // cell, 0, xs.size - 1)),
            int(np.clip(p[1] // cell, 0, ys.size - 1)),
        )

    s, g = cell_of(start), cell_of(goal)
    if not (free[s] and free[g]):
        return False
    reached = np.zeros_like(free)
    reached[s] = True
    while True:
        grown = reached.copy()
        grown[1:, :] |= reached[:-1, :]
        grown[:-1, :] |= reached[1:, :]
        grown[:, 1:] |= grown[:, :-1].copy()
        grown[:, :-1] |= grown[:, 1:].copy()
        grown &= free
        if grown[g]:
            return True
        if np.array_equal(grown, reached):
            return False
        reached = grown


def generate_scenario(
    rng: np.random.Generator,
    airspace: Airspace,
    n_buildings: int,
    footprint_range: tuple[float, float],
    height_range: tuple[float, float],
    corridor_fraction: float,
    start_wall_clearance: float,
    start_altitude: float,
    target_distance_range: tuple[float, float],
    target_altitude_range: tuple[float, float],
    start_keepout: float,
    target_keepout: float,
    path_clearance: float,
    street_width: float = 0.0,
    max_redraws: int = 50,
) -> Scenario:
    """Draw a start, a target and a city with a guaranteed free path between them.

    The leader starts in a random corner's start zone (``start_wall_clearance`` to
    ``start_wall_clearance + 150`` m from both walls) heading for a target drawn
    ``target_distance_range`` away toward the opposite corner (+-20 deg). A share
    ``corridor_fraction`` of the buildings is centred near the start-target line so the city is
    in the way; the rest fall anywhere. No building comes within ``start_keepout`` of the start
    (the whole formation spawns there) or ``target_keepout`` of the target. A city without a
    free path (see :func:`free_path_exists`) is redrawn.

    :param rng: the env's seeded generator (the only randomness used).
    :param airspace: the flyable box.
    :param n_buildings: number of boxes.
    :param footprint_range: (min, max) side length of a footprint in m.
    :param height_range: (min, max) building height in m.
    :param corridor_fraction: share of buildings placed along the route, in [0, 1].
    :param start_wall_clearance: leader's minimum distance to the side walls at start.
    :param start_altitude: leader's start altitude.
    :param target_distance_range: (min, max) horizontal start-target distance.
    :param target_altitude_range: (min, max) target altitude.
    :param start_keepout: building-free radius around the start.
    :param target_keepout: building-free radius around the target.
    :param path_clearance: clearance the free-path check demands.
    :param street_width: minimum gap between two buildings' footprints (they never overlap).
    :param max_redraws: cities drawn before giving up.
    :raises ValueError: when the buildings cannot be placed or no city with a free path is found.
    """
    size = np.array([airspace.size_x, airspace.size_y])
    for _ in range(100):
        corner = rng.integers(0, 2, size=2)  # 0: low wall, 1: high wall, per axis
        offset = start_wall_clearance + rng.uniform(0.0, 150.0, size=2)
        start_xy = np.where(corner == 0, offset, size - offset)
        toward = np.where(corner == 0, 1.0, -1.0)
        heading = np.arctan2(toward[1], toward[0]) + rng.uniform(-np.pi / 9, np.pi / 9)
        dist = rng.uniform(*target_distance_range)
        target_xy = start_xy + dist * np.array([np.cos(heading), np.sin(heading)])
        if np.all(target_xy > target_keepout) and np.all(target_xy < size - target_keepout):
            break
    else:
        raise ValueError(
            "target_distance does not fit in area_size from the start zone; "
            "enlarge area_size or shorten target_distance"
        )
    start = np.array([start_xy[0], start_xy[1], start_altitude])
    target = np.array([target_xy[0], target_xy[1], rng.uniform(*target_altitude_range)])
    centers = np.stack([start_xy, target_xy])
    radii = np.array([start_keepout, target_keepout])

    for _ in range(max_redraws):
        box_min = np.zeros((n_buildings, 3))
        box_max = np.zeros((n_buildings, 3))
        for b in range(n_buildings):
            for _attempt in range(200):
                side = rng.uniform(*footprint_range, size=2)
                if rng.random() < corridor_fraction:
                    along = rng.uniform(0.2, 0.8)
                    normal = np.array([-np.sin(heading), np.cos(heading)])
                    center = start_xy + along * (target_xy - start_xy) + rng.normal(0.0, 150.0) * normal
                else:
                    center = rng.uniform(side / 2, size - side / 2)
                lo, hi = center - side / 2, center + side / 2
                inside = np.all(lo >= 0.0) and np.all(hi <= size)
                if (
                    inside
                    and not _rect_disk_overlap(lo, hi, centers, radii)
                    and not _rects_closer(lo, hi, box_min[:b, :2], box_max[:b, :2], street_width)
                ):
                    break
            else:
                raise ValueError(
                    f"n_buildings={n_buildings} buildings cannot fit around the start and target zones; "
                    "lower n_buildings or building_footprint, or enlarge area_size"
                )
            box_min[b, :2], box_max[b, :2] = lo, hi
            box_max[b, 2] = rng.uniform(*height_range)
        city = City(box_min, box_max)
        if free_path_exists(city, airspace, start, target, path_clearance):
            return Scenario(city=city, start=start, heading=float(heading), target=target)
    raise ValueError(
        f"no city with a free start-target path found in {max_redraws} draws; lower n_buildings or building_footprint"
    )
