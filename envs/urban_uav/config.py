"""All settings of the urban inspection env in one validated dataclass.

Every field is also a keyword argument of ``urban_inspection_v0.parallel_env``,
``urban_inspection_v1.parallel_env``, ``urban_inspection_v2.parallel_env`` and
``urban_inspection_v3.parallel_env``; the defaults are task v0's (v1 changes a few, see
:data:`urban_uav.urban_inspection_v1.SETTINGS`, v2 two more, :data:`urban_uav.urban_inspection_v2.SETTINGS`,
and v3 two in the followers' reward, ``urban_uav.urban_inspection_v3.SETTINGS``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from urban_uav.dynamics import AltitudeHold, SpeedHold, UAVLimits
from urban_uav.rewards import FORMATION_COSTS, RewardWeights, leader_max_gamma

__all__ = ["MAX_FOLLOWERS", "EnvConfig"]

#: Largest swarm the env is tested with (the V-formation's slots and the neighbour slots fit up to it).
MAX_FOLLOWERS = 8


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

    :param n_followers: follower UAVs, 1 to :data:`MAX_FOLLOWERS` (8; more are refused).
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
    :param altitude_control: what the third action commands: ``"pitch"`` the flight-path angle
        (``a * theta_max``, task v0), ``"altitude"`` an altitude in ``altitude_command`` tracked within
        +-theta_max by :class:`~urban_uav.dynamics.AltitudeHold` (task v1; any constant action keeps
        the UAVs inside the airspace's floor and ceiling).
    :param altitude_command: (altitude of action -1, altitude of action +1), inside ``altitude_range``.
    :param altitude_gain: climb rate per metre of altitude error in 1/s; ``altitude_gain * dt <= 1``
        so the altitude never overshoots its command.
    :param speed_control: what the first action commands: ``"acceleration"`` (``a * accel bound``, tasks v0
        and v1) or ``"speed"`` a speed in ``speed_command`` tracked within the acceleration bound by
        :class:`~urban_uav.dynamics.SpeedHold` (a constant action is a constant cruise speed, so a
        deterministic actor's small bias no longer integrates into a standstill).
    :param speed_command: (speed of action -1, speed of action +1) inside ``[0, limits.v_max]``; None: the
        whole range ``(0, limits.v_max)``.
    :param speed_gain: acceleration per m/s of speed error in 1/s; ``speed_gain * dt <= 1`` so the speed
        never overshoots its command.
    :param relative_scale: None: relative position vectors and distances in the observation are
        divided by the larger area side (task v0); a length L in m: mapped to ``v / (|v| + L)``
        (task v1; see :class:`~urban_uav.observation.ObservationLayout`).
    :param progress_shaping: the leader's ``target`` term: ``"clipped"`` progress (task v0 and v1) or
        ``"potential"``-based ``gamma phi(s') - phi(s)`` with ``phi = -d / (v_max dt)``, policy-invariant
        when the learner's gamma is ``shaping_gamma`` (see :func:`~urban_uav.rewards.compute_rewards`).
    :param shaping_gamma: the gamma of the potential-based term; set it to your algorithm's.
    :param formation_cost: the followers' ``formation`` term, with ``x = |d - d_form| / d_form``:
        ``"capped"`` ``-w min(x, 1)`` (task v0 and v1; flat, so without a gradient, beyond ``2 d_form``) or
        ``"saturating"`` ``-w x / (1 + x)`` (the same bound ``w``, a slope at any distance) or ``"closing"``
        ``-w (1 - p) / 2``, ``p`` 1 within ``formation_tolerance`` and else the follower's closing rate on
        its error (see :func:`~urban_uav.rewards.compute_rewards`).
    :param formation_shaping: add potential-based shaping ``gamma phi(s') - phi(s)`` (gamma ``shaping_gamma``)
        to each follower's ``formation`` term, ``phi = -formation_shaping_weight * max(x - formation_tolerance,
        0)`` with ``x = |d - d_form| / d_form`` and ``phi = 0`` at a terminal state: a slope in distance that
        leaves the best policy unchanged (task v3; False in v0-v2).
    :param formation_shaping_weight: ``k`` of ``formation_shaping``, the reward per d_form of formation error
        closed: 0.9 makes closing 100 m worth 0.3, four steps of task v2's closing cost (``w / 2`` = 0.075).
    :param velocity_term_in_tolerance_only: a follower's ``velocity`` term applies only within the formation
        tolerance (outside, matching the leader's speed penalizes catching up); the leader's is unchanged
        (task v3; False in v0-v2).
    :param follower_shared_weight: multiplier ``s`` in [0, 1] on the team-shared ``time``, ``team`` and ``success``
        terms in the followers' rewards, so that their own terms weigh more in their returns; the leader's
        reward and every agent's ``failure`` penalty are unchanged, so the followers' max gamma
        (:func:`~urban_uav.rewards.follower_max_gamma`) stays at or above the team's (a larger ``s`` would
        lower it, so it is refused). 1 in every task version.
    :param leader_formation_weight: ``c >= 0``: the leader's ``formation`` term is ``c`` times the followers' mean
        ``formation`` term, so the leader pays for a broken formation (0 in every task version; the env refuses
        a ``c`` that lowers the leader's max gamma, :func:`~urban_uav.rewards.leader_max_gamma`, below
        ``shaping_gamma``).
    :param leader_velocity_term: keep the leader's ``velocity`` term (agreement with the followers' mean speed
        and heading; True in every task version).
    :param formation_error_observation: add one observation column, the ``formation`` column of
        :class:`~urban_uav.observation.ObservationLayout`: a follower's signed error ``(d - d_form) / d_form`` to
        the leader over 3 (the slot vector saturates far out), the followers' mean for the leader (False in every
        task version).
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
    altitude_control: str = "pitch"
    altitude_command: tuple[float, float] = (30.0, 190.0)
    altitude_gain: float = 0.5
    speed_control: str = "acceleration"
    speed_command: tuple[float, float] | None = None
    speed_gain: float = 0.5
    relative_scale: float | None = None
    progress_shaping: str = "clipped"
    shaping_gamma: float = 0.99
    formation_cost: str = "capped"
    formation_shaping: bool = False
    formation_shaping_weight: float = 0.9
    velocity_term_in_tolerance_only: bool = False
    follower_shared_weight: float = 1.0
    leader_formation_weight: float = 0.0
    leader_velocity_term: bool = True
    formation_error_observation: bool = False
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
        if self.n_followers > MAX_FOLLOWERS:
            raise ValueError(
                f"n_followers must lie in 1..{MAX_FOLLOWERS} (the tested range: the V-formation and "
                f"max_neighbors are sized for it), got {self.n_followers}"
            )
        nb = self.n_buildings
        if isinstance(nb, bool) or not isinstance(nb, int) or nb < 0:
            raise ValueError(f"n_buildings must be an integer >= 0, got {self.n_buildings!r}")
        if self.layout not in ("random", "fixed"):
            raise ValueError(f"layout must be 'random' or 'fixed', got {self.layout!r}")
        if self.render_mode not in (None, "rgb_array", "human"):
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'human', got {self.render_mode!r}")
        for name in (
            "dt",
            "target_radius",
            "formation_distance",
            "formation_tolerance",
            "safe_distance",
            "boundary_margin",
            "collision_radius",
            "ray_range",
            "start_wall_clearance",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(self.street_width) and self.street_width >= 0.0):
            raise ValueError(f"street_width must be a finite number >= 0, got {self.street_width!r}")
        if not 0.0 <= self.corridor_fraction <= 1.0:
            raise ValueError(f"corridor_fraction must lie in [0, 1], got {self.corridor_fraction!r}")
        if not 0.0 <= self.start_speed <= limits.v_max:
            raise ValueError(f"start_speed must lie in [0, limits.v_max={limits.v_max}], got {self.start_speed!r}")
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
            raise ValueError(f"ray_elevations must be a non-empty tuple of angles in (-pi/2, pi/2), got {elev!r}")
        set_(self, "ray_elevations", elev)
        self._check_task_version_settings()
        # Cheap necessary condition; generate_scenario raises if a city still cannot be placed.
        free_area = self.area_size[0] * self.area_size[1] - math.pi * (self.start_keepout**2 + self.target_keepout**2)
        if self.n_buildings * self.building_footprint[0] ** 2 > free_area:
            raise ValueError(
                f"n_buildings={self.n_buildings} buildings of footprint >= {self.building_footprint[0]} m "
                f"cannot fit in area_size {self.area_size}; lower n_buildings or building_footprint"
            )

    def _check_task_version_settings(self) -> None:
        """Validate the settings that tell task v1 from v0 (altitude command, observation, shaping)."""
        if self.altitude_control not in ("pitch", "altitude"):
            raise ValueError(f"altitude_control must be 'pitch' or 'altitude', got {self.altitude_control!r}")
        object.__setattr__(self, "altitude_command", _range("altitude_command", self.altitude_command))
        lo, hi = self.altitude_command
        z_lo, z_hi = self.altitude_range
        if not (z_lo < lo < hi < z_hi):
            raise ValueError(
                f"altitude_command {self.altitude_command} must lie strictly inside altitude_range "
                f"{self.altitude_range} with min < max"
            )
        gain = self.altitude_gain
        if not (isinstance(gain, (int, float)) and math.isfinite(gain) and 0.0 < gain * self.dt <= 1.0):
            raise ValueError(
                f"altitude_gain must be positive with altitude_gain * dt <= 1 (else the altitude "
                f"overshoots its command), got {gain!r} with dt={self.dt}"
            )
        self._check_speed_command()
        scale = self.relative_scale
        if scale is not None and not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
            raise ValueError(f"relative_scale must be None or a positive length in m, got {scale!r}")
        if self.progress_shaping not in ("clipped", "potential"):
            raise ValueError(f"progress_shaping must be 'clipped' or 'potential', got {self.progress_shaping!r}")
        if self.formation_cost not in FORMATION_COSTS:
            raise ValueError(f"formation_cost must be one of {FORMATION_COSTS}, got {self.formation_cost!r}")
        if not (isinstance(self.shaping_gamma, (int, float)) and 0.0 < self.shaping_gamma <= 1.0):
            raise ValueError(f"shaping_gamma must lie in (0, 1], got {self.shaping_gamma!r}")
        if self.progress_shaping == "potential":
            # A terminal state has phi = 0, so a crash far from the target earns up to w.target * max(-phi).
            w = self.reward_weights
            assert isinstance(w, RewardWeights) and isinstance(self.limits, UAVLimits)  # set by __post_init__
            max_bonus = w.target * math.hypot(*self.area_size, z_hi - z_lo) / (self.limits.v_max * self.dt)
            if w.failure * w.failure_penalty <= max_bonus:
                raise ValueError(
                    f"progress_shaping='potential' needs reward_weights failure * failure_penalty above "
                    f"target * max(-phi) = {max_bonus:.1f} (the shaping a crash far from the target "
                    "collects); raise failure_penalty or lower target"
                )
        self._check_follower_reward_settings()

    def _check_follower_reward_settings(self) -> None:
        """Validate the followers' reward settings of task v3 (shaping, velocity term, shared weight)."""
        names = ("formation_shaping", "velocity_term_in_tolerance_only", "leader_velocity_term")
        for name in (*names, "formation_error_observation"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        k = self.formation_shaping_weight
        if isinstance(k, bool) or not (isinstance(k, (int, float)) and math.isfinite(k) and k >= 0.0):
            raise ValueError(f"formation_shaping_weight must be a finite number >= 0, got {k!r}")
        s = self.follower_shared_weight
        if isinstance(s, bool) or not (isinstance(s, (int, float)) and math.isfinite(s) and 0.0 <= s <= 1.0):
            raise ValueError(
                f"follower_shared_weight must lie in [0, 1] (above 1 the followers' per-step costs outgrow the "
                f"unscaled failure penalty: urban_uav.rewards.follower_max_gamma), got {s!r}"
            )
        w = self.reward_weights
        assert isinstance(w, RewardWeights)  # set by __post_init__
        c = self.leader_formation_weight
        if isinstance(c, bool) or not (isinstance(c, (int, float)) and math.isfinite(c) and c >= 0.0):
            raise ValueError(f"leader_formation_weight must be a finite number >= 0, got {c!r}")
        leader_gamma = leader_max_gamma(w, c, self.leader_velocity_term)
        if c and leader_gamma < self.shaping_gamma:
            raise ValueError(
                f"leader_formation_weight={c} lowers the leader's max gamma to {leader_gamma:.4f}, below "
                f"shaping_gamma={self.shaping_gamma} (crashing would pay the leader: "
                "urban_uav.rewards.leader_max_gamma); lower the weight, set leader_velocity_term=False, or raise "
                "reward_weights failure_penalty"
            )
        if self.formation_shaping:
            # A terminal state has phi = 0, so a follower crashing far out collects up to k * max(-phi) at once.
            z_lo, z_hi = self.altitude_range
            far = math.hypot(*self.area_size, z_hi - z_lo) / self.formation_distance - 1.0 - self.formation_tolerance
            # The leader collects c times the followers' mean of it.
            max_bonus = k * max(far, 1.0 - self.formation_tolerance) * max(1.0, c)
            if w.failure * w.failure_penalty <= max_bonus:
                raise ValueError(
                    f"formation_shaping needs reward_weights failure * failure_penalty above "
                    f"formation_shaping_weight * max(-phi) = {max_bonus:.1f} (the shaping a follower crashing far "
                    "from its formation collects); raise failure_penalty or lower formation_shaping_weight"
                )

    def _check_speed_command(self) -> None:
        if self.speed_control not in ("acceleration", "speed"):
            raise ValueError(f"speed_control must be 'acceleration' or 'speed', got {self.speed_control!r}")
        assert isinstance(self.limits, UAVLimits)  # set by __post_init__
        v_max = self.limits.v_max
        command = (0.0, v_max) if self.speed_command is None else _range("speed_command", self.speed_command)
        if not (0.0 <= command[0] < command[1] <= v_max):
            raise ValueError(
                f"speed_command {self.speed_command} must lie inside [0, limits.v_max={v_max}] with min < max"
            )
        object.__setattr__(self, "speed_command", command)
        gain = self.speed_gain
        if not (isinstance(gain, (int, float)) and math.isfinite(gain) and 0.0 < gain * self.dt <= 1.0):
            raise ValueError(
                f"speed_gain must be positive with speed_gain * dt <= 1 (else the speed overshoots its "
                f"command), got {gain!r} with dt={self.dt}"
            )

    @property
    def speed_hold(self) -> SpeedHold | None:
        """The speed-command law of ``speed_control="speed"``, else None."""
        if self.speed_control != "speed":
            return None
        assert self.speed_command is not None  # _check_speed_command replaces None with (0, v_max)
        return SpeedHold(*self.speed_command, self.speed_gain)

    @property
    def altitude_hold(self) -> AltitudeHold | None:
        """The altitude-command law of ``altitude_control="altitude"``, else None."""
        if self.altitude_control != "altitude":
            return None
        return AltitudeHold(*self.altitude_command, self.altitude_gain)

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
