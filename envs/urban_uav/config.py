"""All settings of the urban inspection env in one validated dataclass.

Every field is also a keyword argument of ``urban_inspection_v0.parallel_env``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from urban_uav.dynamics import UAVLimits
from urban_uav.rewards import RewardWeights

__all__ = ["EnvConfig"]


def _range(name: str, value: tuple[float, float], low: float = 0.0) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (min, max) pair of numbers, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and low <= lo <= hi):
        raise ValueError(f"{name} must satisfy {low} <= min <= max (finite), got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class EnvConfig:
    """Settings of :class:`~urban_uav.urban_inspection.UrbanInspectionEnv` (distances in m, angles in rad).

    :param n_followers: follower UAVs (>= 1; 1 to 8 are tested).
    :param n_buildings: buildings (boxes) in the city.
    :param layout: ``"random"`` draws a new city, start and target at every reset; ``"fixed"``
        draws them once from ``layout_seed`` and keeps them for all episodes.
    :param layout_seed: seed of the fixed layout.
    :param max_steps: steps before truncation.
    :param dt: time step in s.
    :param area_size: (x, y) size of the airspace.
    :param altitude_range: (floor, ceiling) of the airspace.
    :param building_footprint: (min, max) footprint side.
    :param building_height: (min, max) building height; heights above the ceiling must be flown around.
    :param corridor_fraction: share of buildings placed along the start-target route.
    :param street_width: minimum gap between buildings (they never overlap).
    :param start_wall_clearance: leader's minimum start distance from the side walls.
    :param start_altitude: start altitude of every UAV.
    :param start_speed: start speed of every UAV.
    :param target_distance: (min, max) start-target horizontal distance.
    :param target_altitude: (min, max) target altitude.
    :param target_radius: the leader reaches the target within this distance.
    :param formation_distance: desired follower-leader distance d_form.
    :param formation_tolerance: relative tolerance on d_form counted by FKR (0.1 = +-10 %).
    :param safe_distance: minimum safety distance d_safe of the obstacle term.
    :param boundary_margin: wall margin m of the boundary term.
    :param collision_radius: two UAVs closer than this collide.
    :param n_ray_azimuths: rays of the range sensor per elevation, evenly spread over 360 deg.
    :param ray_elevations: elevation angles of the ray fan.
    :param ray_range: sensor range.
    :param max_neighbors: neighbour slots in the observation (zero-padded, masked).
    :param theta_max: pitch bound; overrides ``limits.theta_max`` when given.
    :param limits: :class:`~urban_uav.dynamics.UAVLimits` or a dict of its fields.
    :param reward_weights: :class:`~urban_uav.rewards.RewardWeights` or a dict of its fields.
    :param render_mode: None, ``"rgb_array"`` or ``"human"``.
    """

    n_followers: int = 2
    n_buildings: int = 20
    layout: str = "random"
    layout_seed: int = 0
    max_steps: int = 1000
    dt: float = 0.5
    area_size: tuple[float, float] = (2000.0, 2000.0)
    altitude_range: tuple[float, float] = (20.0, 200.0)
    building_footprint: tuple[float, float] = (80.0, 250.0)
    building_height: tuple[float, float] = (40.0, 300.0)
    corridor_fraction: float = 0.5
    street_width: float = 60.0
    start_wall_clearance: float = 400.0
    start_altitude: float = 100.0
    start_speed: float = 10.0
    target_distance: tuple[float, float] = (900.0, 1300.0)
    target_altitude: tuple[float, float] = (60.0, 150.0)
    target_radius: float = 50.0
    formation_distance: float = 300.0
    formation_tolerance: float = 0.1
    safe_distance: float = 30.0
    boundary_margin: float = 50.0
    collision_radius: float = 5.0
    n_ray_azimuths: int = 8
    ray_elevations: tuple[float, ...] = (-math.pi / 8, 0.0, math.pi / 8)
    ray_range: float = 150.0
    max_neighbors: int = 8
    theta_max: float | None = None
    limits: UAVLimits | dict | None = field(default=None)
    reward_weights: RewardWeights | dict | None = field(default=None)
    render_mode: str | None = None

    @classmethod
    def from_kwargs(cls, **kwargs) -> EnvConfig:
        """Build from keyword arguments, naming any unknown one.

        :param kwargs: settings (see the class doc).
        """
        valid = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - valid)
        if unknown:
            raise ValueError(f"unknown env setting(s) {unknown}; valid settings: {sorted(valid)}")
        return cls(**kwargs)

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: normalize in place once
        limits = UAVLimits.coerce(self.limits)
        if self.theta_max is not None:
            limits = UAVLimits.coerce({**limits.__dict__, "theta_max": float(self.theta_max)})
        set_(self, "limits", limits)
        set_(self, "reward_weights", RewardWeights.coerce(self.reward_weights))
        for name in ("n_followers", "max_steps", "n_ray_azimuths", "max_neighbors"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        nb = self.n_buildings
        if isinstance(nb, bool) or not isinstance(nb, int) or nb < 0:
            raise ValueError(f"n_buildings must be an integer >= 0, got {self.n_buildings!r}")
        if self.layout not in ("random", "fixed"):
            raise ValueError(f"layout must be 'random' or 'fixed', got {self.layout!r}")
        if self.render_mode not in (None, "rgb_array", "human"):
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'human', got {self.render_mode!r}")
        for name in (
            "dt", "target_radius", "formation_distance", "formation_tolerance", "safe_distance",
            "boundary_margin", "collision_radius", "ray_range", "start_wall_clearance",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.street_width) and self.street_width >= 0.0):
            raise ValueError(f"street_width must be a finite number >= 0, got {self.street_width!r}")
        if not 0.0 <= self.corridor_fraction <= 1.0:
            raise ValueError(f"corridor_fraction must lie in [0, 1], got {self.corridor_fraction!r}")
        if not 0.0 <= self.start_speed <= limits.v_max:
            raise ValueError(
                f"start_speed must lie in [0, limits.v_max={limits.v_max}], got {self.start_speed!r}"
            )
        set_(self, "area_size", _range("area_size", self.area_size, low=1e-9))
        set_(self, "altitude_range", _range("altitude_range", self.altitude_range))
        set_(self, "building_footprint", _range("building_footprint", self.building_footprint, low=1e-9))
        set_(self, "building_height", _range("building_height", self.building_height, low=1e-9))
        set_(self, "target_distance", _range("target_distance", self.target_distance, low=1e-9))
        set_(self, "target_altitude", _range("target_altitude", self.target_altitude))
        z_lo, z_hi = self.altitude_range
        if z_hi <= z_lo:
            raise ValueError(f"altitude_range must have floor < ceiling, got {self.altitude_range!r}")
        for name in ("start_altitude",):
            if not z_lo < getattr(self, name) < z_hi:
                raise ValueError(f"{name} must lie inside altitude_range {self.altitude_range}")
        if not (z_lo < self.target_altitude[0] and self.target_altitude[1] < z_hi):
            raise ValueError(f"target_altitude must lie inside altitude_range {self.altitude_range}")
        if 2 * self.start_wall_clearance + 150.0 > min(self.area_size):
            raise ValueError(
                f"start_wall_clearance={self.start_wall_clearance} leaves no start zone in area_size "
                f"{self.area_size}; lower it or enlarge area_size"
            )
        if self.start_wall_clearance < self.formation_distance + self.boundary_margin:
            raise ValueError(
                f"start_wall_clearance={self.start_wall_clearance} must be >= formation_distance + "
                f"boundary_margin ({self.formation_distance + self.boundary_margin}) so the formation "
                "spawns inside the airspace"
            )
        if self.building_footprint[1] >= min(self.area_size):
            raise ValueError("building_footprint does not fit in area_size; lower its max")
        elev = tuple(float(e) for e in self.ray_elevations)
        if not elev or any(abs(e) >= math.pi / 2 for e in elev):
            raise ValueError(
                f"ray_elevations must be a non-empty tuple of angles in (-pi/2, pi/2), got {elev!r}"
            )
        set_(self, "ray_elevations", elev)
        # Cheap necessary condition; generate_scenario raises if a city still cannot be placed.
        free_area = self.area_size[0] * self.area_size[1] - math.pi * (
            self.start_keepout**2 + self.target_keepout**2
        )
        if self.n_buildings * self.building_footprint[0] ** 2 > free_area:
            raise ValueError(
                f"n_buildings={self.n_buildings} buildings of footprint >= {self.building_footprint[0]} m "
                f"cannot fit in area_size {self.area_size}; lower n_buildings or building_footprint"
            )

    @property
    def n_agents(self) -> int:
        return self.n_followers + 1

    @property
    def start_keepout(self) -> float:
        """Building-free radius around the leader start: the formation plus two safety distances."""
        return self.formation_distance + 2.0 * self.safe_distance

    @property
    def target_keepout(self) -> float:
        """Building-free radius around the target."""
        return self.target_radius + 2.0 * self.safe_distance
