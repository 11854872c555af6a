"""3-DOF point-mass UAV dynamics, shared by the leader and the followers.

Every function works on stacked arrays (one row per UAV) so one call advances the whole swarm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import overload

import numpy as np

from urban_uav.settings import coerce_settings

__all__ = [
    "AltitudeHold",
    "LinearCommand",
    "SpeedHold",
    "UAVLimits",
    "formation_slots",
    "integrate",
    "velocity",
    "wrap_angle",
]


@dataclass(frozen=True)
class UAVLimits:
    """Kinematic limits per role (defaults: the paper's table of UAV parameters).

    The paper's pitch range was lost in extraction; we use +-pi/6 rad (30 deg), a common
    limit for fixed-wing inspection UAVs, so a UAV climbs or sinks at most v/2 m/s.

    :param v_max: top speed in m/s (speed is clipped to ``[0, v_max]``).
    :param leader_accel: leader acceleration bound in m/s^2 (action 1 maps to it).
    :param follower_accel: follower acceleration bound in m/s^2.
    :param leader_yaw_rate: leader yaw-rate bound in rad/s.
    :param follower_yaw_rate: follower yaw-rate bound in rad/s.
    :param theta_max: pitch (flight-path angle) bound in rad, the same for both roles.
    """

    v_max: float = 18.0
    leader_accel: float = 1.0
    follower_accel: float = 1.5
    leader_yaw_rate: float = 0.55
    follower_yaw_rate: float = 0.6
    theta_max: float = math.pi / 6

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"limits.{f.name} must be a positive finite number, got {value!r}")
        if self.theta_max >= math.pi / 2:
            raise ValueError(f"limits.theta_max must be below pi/2 rad, got {self.theta_max!r}")

    @classmethod
    def coerce(cls, value: UAVLimits | dict | None) -> UAVLimits:
        """Accept an instance, a dict of field overrides, or None (the defaults).

        :param value: what the user passed as ``limits``.
        """
        return coerce_settings(cls, value, "limits")

    def scales(self, n_followers: int) -> tuple[np.ndarray, np.ndarray]:
        """Per-UAV action scales (row 0 the leader): acceleration and yaw-rate bounds.

        :param n_followers: number of follower rows after the leader.
        """
        accel = np.array([self.leader_accel] + [self.follower_accel] * n_followers)
        yaw = np.array([self.leader_yaw_rate] + [self.follower_yaw_rate] * n_followers)
        return accel, yaw


@dataclass(frozen=True)
class LinearCommand:
    """A normalized action ``a`` in [-1, 1] as a commanded value ``low + (a + 1) (high - low) / 2``, tracked by a
    proportional law of gain ``gain`` (1/s): the base of :class:`AltitudeHold` and :class:`SpeedHold`.

    :param low: value commanded by action -1.
    :param high: value commanded by action +1.
    :param gain: rate of change per unit of error, 1/s.
    """

    low: float
    high: float
    gain: float

    def command(self, action: np.ndarray) -> np.ndarray:
        """Commanded values of normalized actions (clipped to [-1, 1]).

        :param action: the action component(s).
        """
        a = np.minimum(np.maximum(action, -1.0), 1.0)
        return self.low + (a + 1.0) * (0.5 * (self.high - self.low))

    def action(self, value: np.ndarray) -> np.ndarray:
        """The normalized action that commands ``value`` (clipped to the command range).

        :param value: commanded value(s).
        """
        return np.clip(2.0 * (value - self.low) / (self.high - self.low) - 1.0, -1.0, 1.0)


@dataclass(frozen=True)
class AltitudeHold(LinearCommand):
    """The third action as a commanded altitude, tracked by a proportional climb law (task v1).

    ``h_cmd = low + (a + 1) (high - low) / 2``; the climb rate ``gain (h_cmd - h)`` becomes a
    flight-path angle ``theta = arcsin(clip(gain (h_cmd - h) / v, -sin theta_max, sin theta_max))``.
    One step then moves ``v dt sin theta`` = at most ``gain dt |h_cmd - h|`` towards ``h_cmd``, so with
    ``gain * dt <= 1`` the altitude never overshoots: from a start inside ``[low, high]`` a UAV stays in
    ``[low, high]`` whatever it is commanded, and the +-theta_max limit is kept.

    :param low: altitude commanded by action -1, m.
    :param high: altitude commanded by action +1, m.
    :param gain: climb rate per metre of altitude error, 1/s.
    """

    def pitch(self, action: np.ndarray, z: np.ndarray, speed: np.ndarray, theta_max: float) -> np.ndarray:
        """Flight-path angles that track the commanded altitudes.

        :param action: third action component per UAV, shape (N,).
        :param z: current altitudes, shape (N,).
        :param speed: speeds the step is flown at, shape (N,).
        :param theta_max: the flight-path angle bound, rad.
        """
        sin_max = math.sin(theta_max)
        climb = self.gain * (self.command(action) - z)
        # A stopped UAV gets +-theta_max (or 0 on target): it moves no metre either way.
        sin_theta = np.clip(climb / np.maximum(speed, 1e-9), -sin_max, sin_max)
        return np.arcsin(sin_theta)


@dataclass(frozen=True)
class SpeedHold(LinearCommand):
    """The first action as a commanded speed, tracked within the acceleration bound (``speed_control="speed"``).

    ``v_cmd = low + (a + 1) (high - low) / 2``; the acceleration is ``clip(gain (v_cmd - v), -a_max, a_max)``.
    One step changes the speed by at most ``gain dt |v_cmd - v|`` towards ``v_cmd``, so with ``gain * dt <= 1``
    it never overshoots, and a constant action is a constant cruise speed. With the acceleration action a
    constant action integrates: a deterministic actor's small negative bias brakes the UAV to a standstill.

    :param low: speed commanded by action -1, m/s.
    :param high: speed commanded by action +1, m/s.
    :param gain: acceleration per m/s of speed error, 1/s.
    """

    def acceleration(self, action: np.ndarray, speed: np.ndarray, accel_scale: np.ndarray) -> np.ndarray:
        """Accelerations that track the commanded speeds.

        :param action: first action component per UAV, shape (N,).
        :param speed: current speeds, shape (N,).
        :param accel_scale: per-UAV acceleration bound, shape (N,).
        """
        return np.minimum(np.maximum(self.gain * (self.command(action) - speed), -accel_scale), accel_scale)


@overload
def wrap_angle(angle: np.ndarray) -> np.ndarray: ...


@overload
def wrap_angle(angle: float) -> float: ...


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to ``[-pi, pi)``.

    :param angle: angle(s) in rad.
    """
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def integrate(
    pos: np.ndarray,
    speed: np.ndarray,
    heading: np.ndarray,
    action: np.ndarray,
    accel_scale: np.ndarray,
    yaw_scale: np.ndarray,
    limits: UAVLimits,
    dt: float,
    altitude_hold: AltitudeHold | None = None,
    speed_hold: SpeedHold | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Advance every UAV by one step of ``dt`` (explicit Euler, as the paper's model).

    v <- clip(v + a dt, 0, v_max) (a the commanded acceleration, or with ``speed_hold`` the one that tracks
    the commanded speed); psi <- wrap(psi + omega dt); theta <- theta_cmd (or, with
    ``altitude_hold``, the angle that tracks the commanded altitude at the new v);
    p <- p + v dt (cos theta cos psi, cos theta sin psi, sin theta), using the new v, psi, theta.

    :param pos: positions, shape (N, 3).
    :param speed: speeds, shape (N,).
    :param heading: headings psi, shape (N,).
    :param action: normalized actions in [-1, 1], shape (N, 3): (accel, yaw rate, pitch command).
    :param accel_scale: per-UAV acceleration bound, shape (N,).
    :param yaw_scale: per-UAV yaw-rate bound, shape (N,).
    :param limits: the kinematic limits (v_max, theta_max).
    :param dt: time step in s.
    :param altitude_hold: None: the third action is the pitch command (task v0); else the law that
        turns it into a commanded altitude (task v1).
    :param speed_hold: None: the first action is the acceleration command (tasks v0, v1); else the law that
        turns it into a commanded speed (``speed_control="speed"``).
    :return: new (pos, speed, heading, pitch, velocity (N, 3)).
    """
    # Ufunc min/max rather than np.clip: with a few rows the wrapper overhead dominates.
    a = np.minimum(np.maximum(action, -1.0), 1.0)
    accel = a[:, 0] * accel_scale if speed_hold is None else speed_hold.acceleration(a[:, 0], speed, accel_scale)
    speed = np.minimum(np.maximum(speed + accel * dt, 0.0), limits.v_max)
    heading = wrap_angle(heading + a[:, 1] * yaw_scale * dt)
    if altitude_hold is None:
        pitch = a[:, 2] * limits.theta_max
    else:
        pitch = altitude_hold.pitch(a[:, 2], pos[:, 2], speed, limits.theta_max)
    vel = velocity(speed, heading, pitch)
    return pos + vel * dt, speed, heading, pitch, vel


def velocity(speed: np.ndarray, heading: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Velocity vectors v (cos theta cos psi, cos theta sin psi, sin theta), shape (N, 3).

    :param speed: shape (N,).
    :param heading: shape (N,).
    :param pitch: shape (N,).
    """
    vel = np.empty((speed.shape[0], 3))
    horizontal = speed * np.cos(pitch)
    vel[:, 0] = horizontal * np.cos(heading)
    vel[:, 1] = horizontal * np.sin(heading)
    vel[:, 2] = speed * np.sin(pitch)
    return vel


def formation_slots(n_followers: int, distance: float) -> np.ndarray:
    """V-formation slot offsets in the leader's heading frame (x forward, y left), shape (n, 2).

    Slots lie on the ``distance`` circle around the leader: behind-left at 135 deg from the
    heading, behind-right at -135 deg, then pairs further back (alternating left, right) spaced
    by at most 12 deg (11 deg for 8 followers, > 55 m apart at 300 m).

    :param n_followers: number of slots.
    :param distance: formation distance d_form.
    """
    pairs = (n_followers + 1) // 2
    spacing = min(np.deg2rad(12.0), np.deg2rad(44.0) / max(pairs, 1))
    k = np.arange(n_followers)
    angle = np.where(k % 2 == 0, 1.0, -1.0) * (np.deg2rad(135.0) + (k // 2) * spacing)
    return distance * np.stack((np.cos(angle), np.sin(angle)), axis=1)
