"""A scripted, non-learning controller: potential fields for the leader, a PD formation law for followers.

It reads nothing but each agent's own observation (de-normalized with the env's
:meth:`~urban_uav.observation.ObservationLayout.normalization`), so it is a fair classical
baseline for the learned policies.
"""

from __future__ import annotations

import numpy as np

from urban_uav.city import ray_fan
from urban_uav.config import EnvConfig
from urban_uav.dynamics import UAVLimits
from urban_uav.observation import NEIGHBOR_FEATURES, ObservationLayout

__all__ = ["ScriptedPlanner"]


class ScriptedPlanner:
    """Artificial-potential-field leader and formation-keeping followers, vectorized over agents.

    Leader: attraction to the target plus repulsion from the range-sensor hits on buildings, the
    side walls and close UAVs; a tangential (vortex) share of the repulsion slides the UAV along
    a facade instead of stalling in front of it. Followers: the leader's velocity plus a PD term on
    the formation-slot error, with the same repulsion. Desired velocities become commands through
    proportional laws on heading, speed and climb: a climb angle in task v0, in task v1
    (``altitude_control="altitude"``) the altitude whose tracking law gives that climb rate; an
    acceleration towards the speed goal, or with ``speed_control="speed"`` the speed goal itself.

    :param env: the env (anything with a ``config`` :class:`~urban_uav.config.EnvConfig`), the
        config itself, or a dict of env settings.
    :param cruise_speed: leader speed in free air, m/s.
    :param influence: distance at which building hits start to repel, m.
    :param formation_gain: follower speed per metre of slot error, 1/s.
    """

    def __init__(
        self,
        env: object,
        cruise_speed: float = 11.0,
        influence: float = 110.0,
        formation_gain: float = 0.06,
    ) -> None:
        if isinstance(env, EnvConfig):
            cfg = env
        elif isinstance(env, dict):
            cfg = EnvConfig.from_kwargs(**env)
        elif isinstance(env_cfg := getattr(getattr(env, "unwrapped", env), "config", None), EnvConfig):
            cfg = env_cfg
        else:
            raise ValueError("env must be an UrbanInspectionEnv, an EnvConfig or a dict of env settings")
        self.config = cfg
        self.layout = ObservationLayout.for_config(cfg)
        self._scale, self._offset = self.layout.normalization(cfg)
        self._altitude_hold = cfg.altitude_hold
        self._speed_hold = cfg.speed_hold
        self.agents = ["leader"] + [f"follower_{i}" for i in range(cfg.n_followers)]
        az, el = ray_fan(cfg.n_ray_azimuths, cfg.ray_elevations)
        self._ray_xy = np.stack((np.cos(az), np.sin(az)), axis=1)
        self._sin_el = np.sin(el)
        # Rays tilted up or down see roofs and the floor; they count half for horizontal repulsion.
        self._ray_weight = np.where(np.abs(el) < 1e-6, 1.0, 0.5)
        self.cruise_speed = cruise_speed
        self.influence = influence
        self.formation_gain = formation_gain

    # ------------------------------------------------------------------ public API
    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Actions for every agent present in ``observations``.

        :param observations: ``{agent: observation}`` as returned by the env.
        :return: ``{agent: action (3,) float32}``.
        """
        names = [a for a in self.agents if a in observations]
        actions = self.act_array(np.stack([observations[a] for a in names]))
        return {a: actions[i] for i, a in enumerate(names)}

    def predict(
        self,
        observation: np.ndarray,
        state: object = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """SB3-style prediction on stacked observations.

        :param observation: shape (n_agents, obs_dim) or (n_envs, n_agents, obs_dim).
        :param state: ignored (the planner is stateless).
        :param episode_start: ignored.
        :param deterministic: ignored (the planner is deterministic).
        :return: (actions of shape (..., 3), None).
        """
        obs = np.asarray(observation, dtype=float)
        if obs.ndim not in (2, 3) or obs.shape[-1] != self.layout.obs_dim:
            raise ValueError(
                f"observation must have shape (n_agents, {self.layout.obs_dim}) or "
                f"(n_envs, n_agents, {self.layout.obs_dim}), got {obs.shape}"
            )
        actions = self.act_array(obs.reshape(-1, obs.shape[-1]))
        return actions.reshape(*obs.shape[:-1], 3), None

    def act_array(self, obs: np.ndarray) -> np.ndarray:
        """Actions for a stack of observations of any agents (the role flag tells them apart).

        :param obs: shape (M, obs_dim).
        :return: shape (M, 3) float32 in [-1, 1].
        """
        cfg, lay = self.config, self.layout
        assert isinstance(cfg.limits, UAVLimits)  # EnvConfig.__post_init__ coerces it
        raw = (np.asarray(obs, dtype=float) - self._offset) / self._scale
        if cfg.relative_scale is not None:
            lay.expand_relative(raw, cfg.relative_scale)
        leader = raw[:, lay.role.start] > 0.0
        speed, pitch = raw[:, 3], raw[:, 6]
        sin_h, cos_h = raw[:, 4], raw[:, 5]
        z = raw[:, 2]
        ref = raw[:, lay.ref]
        v_max = cfg.limits.v_max
        own_vel = np.stack((speed * np.cos(pitch), np.zeros_like(speed), speed * np.sin(pitch)), axis=1)

        # Desired velocity (heading frame) before obstacle handling.
        target = ref[:, 0:3]
        target_h = np.linalg.norm(target[:, :2], axis=1, keepdims=True)
        want = np.zeros((raw.shape[0], 3))
        want[:, :2] = self.cruise_speed * target[:, :2] / np.maximum(target_h, 1e-6)
        want[:, 2] = np.clip(0.25 * target[:, 2], -4.0, 4.0)
        lead_vel = own_vel + ref[:, 8:11]
        slot = ref[:, 4:7]
        catch_up = self.formation_gain * slot
        norm = np.linalg.norm(catch_up[:, :2], axis=1, keepdims=True)
        catch_up[:, :2] *= np.minimum(1.0, 8.0 / np.maximum(norm, 1e-6))
        follow = lead_vel + catch_up
        follow[:, 2] = lead_vel[:, 2] + np.clip(0.2 * slot[:, 2], -3.0, 3.0)
        want = np.where(leader[:, None], want, follow)

        # Repulsion from buildings seen by the rays (floor/ceiling hits are recognized and skipped).
        rays = raw[:, lay.rays]
        with np.errstate(divide="ignore"):
            plane = np.where(
                self._sin_el < 0.0,
                (z[:, None] - cfg.altitude_range[0]) / -self._sin_el,
                (cfg.altitude_range[1] - z[:, None]) / self._sin_el,
            )
        plane = np.where(np.abs(self._sin_el) < 1e-6, np.inf, plane)
        building = rays < np.minimum(plane - 2.0, cfg.ray_range - 1e-3)
        push = np.where(building, ((self.influence - rays) / self.influence).clip(0.0, 1.0) ** 2, 0.0)
        push *= self._ray_weight
        rep = -(push @ self._ray_xy)  # away from hits, heading frame (M, 2)

        # Side walls (world axes) rotated into the heading frame.
        walls = raw[:, lay.walls]
        w_push = ((150.0 - walls[:, :4]) / 150.0).clip(0.0, 1.0) ** 2
        world = np.stack((w_push[:, 0] - w_push[:, 1], w_push[:, 2] - w_push[:, 3]), axis=1)
        rep[:, 0] += cos_h * world[:, 0] + sin_h * world[:, 1]
        rep[:, 1] += cos_h * world[:, 1] - sin_h * world[:, 0]

        # Close UAVs.
        nb = raw[:, lay.neighbors].reshape(raw.shape[0], -1, NEIGHBOR_FEATURES)
        d_nb = np.linalg.norm(nb[..., :2], axis=-1)
        close = (nb[..., 6] > 0.5) & (d_nb < 1.5 * cfg.safe_distance)
        k = np.where(close, (1.5 * cfg.safe_distance - d_nb) / (1.5 * cfg.safe_distance), 0.0)
        rep -= np.einsum("mk,mkj->mj", k / np.maximum(d_nb, 1e-6), nb[..., :2])

        # Vortex: slide along the obstacle, on the side closer to the desired direction.
        strength = np.linalg.norm(rep, axis=1, keepdims=True)
        tangent = np.stack((-rep[:, 1], rep[:, 0]), axis=1)
        want_dir = want[:, :2] / np.maximum(np.linalg.norm(want[:, :2], axis=1, keepdims=True), 1e-6)
        # Head-on (the goal straight behind the obstacle) a stateless rule would flip sides from step
        # to step and stall; there it always goes left.
        bias = np.einsum("mj,mj->m", tangent, want_dir)
        side = np.where(bias > 0.3 * strength[:, 0], 1.0, np.where(bias < -0.3 * strength[:, 0], -1.0, 1.0))
        side = side[:, None]
        steer = want_dir + 2.5 * rep + 1.5 * side * tangent
        steer_dir = steer / np.maximum(np.linalg.norm(steer, axis=1, keepdims=True), 1e-6)
        want_speed = np.linalg.norm(want[:, :2], axis=1)
        # Slow down when the way ahead is blocked, so turns are tighter.
        want_speed = want_speed / (1.0 + 1.5 * strength[:, 0])
        # The leader waits for followers that fall behind the formation distance.
        lag = np.where(nb[..., 6] > 0.5, np.linalg.norm(nb[..., :3], axis=-1), 0.0).max(axis=1)
        lag = lag - 1.1 * cfg.formation_distance
        want_speed = np.where(leader, want_speed * np.clip(1.0 - lag / 100.0, 0.3, 1.0), want_speed)
        want_speed = np.clip(want_speed, 4.0, v_max)

        # Altitude: keep off the floor and ceiling.
        lo, hi = cfg.altitude_range
        climb = want[:, 2] + np.clip((lo + 45.0 - z) * 0.3, 0.0, 5.0)
        climb -= np.clip((z - (hi - 45.0)) * 0.3, 0.0, 5.0)

        heading_err = np.arctan2(steer_dir[:, 1], steer_dir[:, 0])
        yaw_max = np.where(leader, cfg.limits.leader_yaw_rate, cfg.limits.follower_yaw_rate)
        acc_max = np.where(leader, cfg.limits.leader_accel, cfg.limits.follower_accel)
        out = np.empty((raw.shape[0], 3))
        out[:, 1] = np.clip(1.5 * heading_err / (yaw_max * cfg.dt * 2.0), -1.0, 1.0)
        # Slow down in sharp turns (a smaller turn radius), speed up when aligned.
        speed_goal = want_speed * np.cos(heading_err).clip(0.3, 1.0)
        if self._speed_hold is None:
            out[:, 0] = np.clip((speed_goal - speed) / (acc_max * 2.0), -1.0, 1.0)
        else:  # the speed goal itself: the hold law tracks it within the acceleration bound
            out[:, 0] = self._speed_hold.action(speed_goal)
        hold = self._altitude_hold
        if hold is None:
            theta = np.arctan2(climb, np.maximum(speed, 1.0))
            out[:, 2] = np.clip(theta / cfg.limits.theta_max, -1.0, 1.0)
        else:  # the altitude whose error the hold law turns into this climb rate
            out[:, 2] = hold.action(z + climb / hold.gain)
        return out.astype(np.float32)
