"""The urban low-altitude multi-UAV cooperative inspection task as a PettingZoo ParallelEnv."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import cast

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec

from urban_uav.city import (
    Airspace,
    Scenario,
    cast_rays,
    closest_approach_sq,
    generate_scenario,
    point_box_distance,
    ray_fan,
    segment_hits_boxes,
)
from urban_uav.config import EnvConfig
from urban_uav.dynamics import UAVLimits, formation_slots, integrate, velocity
from urban_uav.history import EpisodeHistory
from urban_uav.metrics import EpisodeMetricsTracker
from urban_uav.observation import NEIGHBOR_FEATURES, ObservationLayout
from urban_uav.rewards import RewardWeights, compute_rewards, terms_dict

__all__ = ["STATE_FEATURES", "UrbanInspectionEnv", "aec_factories"]

#: Features per UAV in :meth:`UrbanInspectionEnv.state`.
STATE_FEATURES = 8


class UrbanInspectionEnv(ParallelEnv):
    """One leader and ``n_followers`` followers inspect a target across a seeded 3-D city.

    Agents ``"leader", "follower_0", ...`` act simultaneously with actions in [-1, 1]^3
    (acceleration, yaw rate, and a pitch command (task v0) or a commanded altitude (task v1,
    ``altitude_control="altitude"``); scaled per role, see :class:`~urban_uav.dynamics.UAVLimits`).
    All agents share one observation space (layout in
    :class:`~urban_uav.observation.ObservationLayout`) and end together: success (the leader within
    ``target_radius`` of the target) or failure (a collision or leaving the airspace) terminates
    everyone, ``max_steps`` truncates everyone. Every step's ``info[agent]["reward_terms"]`` holds
    that agent's weighted reward terms; the final info adds ``is_success``, ``end_detail`` (see
    :data:`~urban_uav.metrics.END_DETAILS`) and ``episode_metrics``. Actions must be finite: NaN or
    inf raise a ValueError naming the agent.

    Besides the PettingZoo dict API, :meth:`step_arrays` takes and returns stacked arrays in
    ``possible_agents`` order, for adapters that would stack the dicts anyway.

    :param kwargs: any field of :class:`~urban_uav.config.EnvConfig`.
    """

    metadata = {
        "name": "urban_inspection_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(self, **kwargs) -> None:
        cfg = EnvConfig.from_kwargs(**kwargs)
        # EnvConfig.__post_init__ coerces both (a dict or None becomes the dataclass).
        assert isinstance(cfg.limits, UAVLimits) and isinstance(cfg.reward_weights, RewardWeights)
        self.config = cfg
        self.render_mode = cfg.render_mode
        self.limits: UAVLimits = cfg.limits
        self.weights: RewardWeights = cfg.reward_weights
        n = cfg.n_agents
        self.possible_agents = ["leader"] + [f"follower_{i}" for i in range(cfg.n_followers)]
        self.agents: list[str] = []
        self.airspace = Airspace(*cfg.area_size, *cfg.altitude_range)
        az, el = ray_fan(cfg.n_ray_azimuths, cfg.ray_elevations)
        self._ray_az, self._ray_cos_el, self._ray_sin_el = az, np.cos(el), np.sin(el)
        self.obs_layout = ObservationLayout.for_config(cfg)
        dim = self.obs_layout.obs_dim
        # Equal but distinct space objects, so per-agent seeding (PettingZoo's seed tests) works.
        self.observation_spaces = {a: spaces.Box(-1.0, 1.0, (dim,), np.float32) for a in self.possible_agents}
        self.action_spaces = {a: spaces.Box(-1.0, 1.0, (3,), np.float32) for a in self.possible_agents}
        self.state_space = spaces.Box(-1.0, 1.0, (STATE_FEATURES * n + 3,), np.float32)
        self._accel_scale, self._yaw_scale = self.limits.scales(cfg.n_followers)
        self._altitude_hold = cfg.altitude_hold
        self._speed_hold = cfg.speed_hold
        self._shaping_gamma = cfg.shaping_gamma if cfg.progress_shaping == "potential" else None
        self._formation_shaping = cfg.formation_shaping_weight if cfg.formation_shaping else None
        self._slots = formation_slots(cfg.n_followers, cfg.formation_distance)
        self._low, self._high = self.airspace.low, self.airspace.high
        self._formation_tol = cfg.formation_tolerance * cfg.formation_distance
        self._role = np.where(np.arange(n) == 0, 1.0, -1.0)
        self._rows = np.arange(n)[:, None]
        self._dirs = np.empty((n, az.size, 3))
        self._dirs[..., 2] = self._ray_sin_el
        self._build_obs_buffers()
        self._rng = np.random.default_rng()
        self._fixed: Scenario | None = None
        self.scenario: Scenario | None = None
        self.history: EpisodeHistory | None = None
        self._metrics = EpisodeMetricsTracker(cfg.dt)
        self._fig = None

    @property
    def max_steps(self) -> int:
        """The episode length at which every agent is truncated (learners read it for episode budgets)."""
        return self.config.max_steps

    # ------------------------------------------------------------------ PettingZoo API
    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Draw (or reuse, with ``layout="fixed"``) a city and spawn the formation.

        :param seed: seeds the env's generator (cities, starts, targets); None keeps the stream.
        :param options: ``{"scenario": Scenario}`` flies a given city, start and target (custom
            layouts, tests); other keys are ignored.
        :return: (observations, infos) keyed by agent.
        """
        obs = self.reset_arrays(seed, (options or {}).get("scenario"))
        return (
            {a: obs[i] for i, a in enumerate(self.agents)},
            {a: {} for a in self.agents},
        )

    def step(self, actions: dict[str, np.ndarray]):
        """Advance every UAV one ``dt``.

        :param actions: an action of shape (3,) in [-1, 1] for every live agent.
        :return: observations, rewards, terminations, truncations, infos (dicts keyed by agent).
        """
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"actions is missing agents {missing}; give one action per agent")
        stacked = np.empty((len(self.agents), 3))
        for i, a in enumerate(self.agents):
            act = np.asarray(actions[a], dtype=float)
            if act.shape != (3,):
                raise ValueError(f"actions[{a!r}] must have shape (3,), got {act.shape}")
            stacked[i] = act
        agents = self.agents
        obs, rewards, terminated, truncated, info = self.step_arrays(stacked)
        terms = info["reward_terms"]
        infos = {a: {"reward_terms": terms_dict(terms, i)} for i, a in enumerate(agents)}
        if terminated or truncated:
            for a in agents:
                infos[a]["is_success"] = info["is_success"]
                infos[a]["end_detail"] = info["end_detail"]
                infos[a]["end_agents"] = info["end_agents"]
                infos[a]["episode_metrics"] = dict(info["episode_metrics"])
        return (
            {a: obs[i] for i, a in enumerate(agents)},
            {a: float(rewards[i]) for i, a in enumerate(agents)},
            dict.fromkeys(agents, terminated),
            dict.fromkeys(agents, truncated),
            infos,
        )

    def state(self) -> np.ndarray:
        """Global state for centralized critics (float32, in [-1, 1], shape ``state_space.shape``).

        Per UAV in ``possible_agents`` order: normalized position (3), normalized speed, sin and cos
        heading, pitch / theta_max, role flag; then the normalized target (3). The buildings are
        left out (a critic sees them only through the agents' observations).
        """
        n = self.config.n_agents
        out = np.empty((n, STATE_FEATURES))
        self._own_raw(out)
        out[:, :7] = out[:, :7] * self._obs_scale[:7] + self._obs_offset[:7]
        out[:, 7] = self._role
        assert self.scenario is not None  # set by reset_arrays, like the positions read above
        target = self.scenario.target * self._obs_scale[:3] + self._obs_offset[:3]
        return np.clip(np.concatenate((out.ravel(), target)), -1.0, 1.0).astype(np.float32)

    def render(self):
        """``"rgb_array"``: an HxWx3 uint8 frame of the current episode; ``"human"``: draw it in a window."""
        if self.render_mode is None:
            return None
        from urban_uav import render as _render  # matplotlib only when rendering

        if self.render_mode == "rgb_array":
            return _render.render_frame(self.history)
        self._fig = _render.show_frame(self.history, self._fig)
        return None

    def close(self) -> None:
        if self._fig is not None:
            from urban_uav import render as _render

            _render.close_figure(self._fig)
            self._fig = None

    # ------------------------------------------------------------------ array API
    def reset_arrays(self, seed: int | None = None, scenario: Scenario | None = None) -> np.ndarray:
        """Like :meth:`reset` but returns the stacked observations, shape (N, obs_dim).

        :param seed: see :meth:`reset`.
        :param scenario: a given city, start and target instead of a drawn one.
        """
        cfg = self.config
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if scenario is not None:
            if not isinstance(scenario, Scenario):
                raise ValueError(f"options['scenario'] must be a Scenario, got {type(scenario).__name__}")
            self.scenario = scenario
        elif cfg.layout == "fixed":
            if self._fixed is None:
                self._fixed = self._draw_scenario(np.random.default_rng(cfg.layout_seed))
            self.scenario = self._fixed
        else:
            self.scenario = self._draw_scenario(self._rng)
        sc = self.scenario
        n = cfg.n_agents
        c, s = np.cos(sc.heading), np.sin(sc.heading)
        self._pos = np.repeat(sc.start[None, :], n, axis=0)
        self._pos[1:, 0] += c * self._slots[:, 0] - s * self._slots[:, 1]
        self._pos[1:, 1] += s * self._slots[:, 0] + c * self._slots[:, 1]
        self._speed = np.full(n, cfg.start_speed)
        self._heading = np.full(n, sc.heading)
        self._pitch = np.zeros(n)
        self._vel = velocity(self._speed, self._heading, self._pitch)
        self._box_min, self._box_max = sc.city.box_min, sc.city.box_max
        self._t = 0
        self._target_dist = math.dist(self._pos[0], sc.target)
        self.agents = self.possible_agents[:]
        self._metrics.reset()
        self.history = EpisodeHistory(
            self.airspace,
            sc.city,
            sc.target,
            cfg.target_radius,
            cfg.formation_distance,
            cfg.dt,
            self.possible_agents[:],
        )
        self.history.record(self._pos)
        rel, dist = self._pairwise()
        self._leader_dist = dist[0, 1:]  # each follower's, for formation_cost="closing"
        return self._observe(point_box_distance(self._pos, self._box_min, self._box_max), rel, dist)

    def step_arrays(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool, bool, dict]:
        """Advance one step with stacked actions.

        :param action: shape (N, 3) in ``possible_agents`` order.
        :return: observations (N, obs_dim) float32, rewards (N,), terminated, truncated, info with
            ``reward_terms`` ({term: (N,)}) and, at the episode's end, ``is_success``, ``end_detail``,
            ``end_agents`` (the agents whose collision or airspace exit ended it; empty for a success or a
            timeout) and ``episode_metrics``.
        """
        cfg = self.config
        action = np.asarray(action, dtype=float)
        if action.shape != (cfg.n_agents, 3):
            raise ValueError(f"action must have shape ({cfg.n_agents}, 3), got {action.shape}")
        if not self.agents:
            raise RuntimeError("step called on a finished episode; call reset() first")
        assert self.scenario is not None and self.history is not None  # live agents: reset_arrays set them
        self._check_finite(action)
        p0 = self._pos
        pos, speed, heading, pitch, vel = integrate(
            p0,
            self._speed,
            self._heading,
            action,
            self._accel_scale,
            self._yaw_scale,
            self.limits,
            cfg.dt,
            self._altitude_hold,
            self._speed_hold,
        )
        self._pos, self._speed, self._heading, self._pitch, self._vel = pos, speed, heading, pitch, vel
        self._t += 1
        box_d = point_box_distance(pos, self._box_min, self._box_max)
        seg = pos - p0
        seg_len = np.sqrt(np.einsum("nk,nk->n", seg, seg))
        # A segment lies within seg_len of its end point, so farther boxes cannot be hit.
        hit_building = segment_hits_boxes(p0, pos, self._box_min, self._box_max, box_d <= seg_len[:, None])
        rel, dist = self._pairwise()
        # Per UAV: hit a building or came within the collision radius of another; outside the airspace.
        collider = hit_building | (closest_approach_sq(p0, rel) < cfg.collision_radius**2).any(axis=1)
        collided = bool(collider.any())
        walls = self.airspace.wall_distances(pos)
        outside = (walls < 0.0).any(axis=1)
        out_of_bounds = bool(outside.any())
        failure = collided or out_of_bounds

        target = self.scenario.target
        d_now = math.dist(pos[0], target)
        # Arrival along the leader's segment, so a fast pass cannot skip the sphere.
        to_target = target - p0[0]
        u = min(max(float(to_target @ seg[0]) / (float(seg_len[0]) ** 2 + 1e-12), 0.0), 1.0)
        success = (not failure) and math.dist(to_target, u * seg[0]) <= cfg.target_radius

        obstacle = dist.min(axis=1)
        if box_d.shape[1]:
            obstacle = np.minimum(obstacle, box_d.min(axis=1))
        leader_d = dist[0, 1:]
        rewards, terms = compute_rewards(
            self.weights,
            wall_distance=walls.min(axis=1),
            obstacle_distance=obstacle,
            target_distance=(self._target_dist, d_now),
            leader_distances=leader_d,
            speed=speed,
            heading=heading,
            boundary_margin=cfg.boundary_margin,
            safe_distance=cfg.safe_distance,
            formation_distance=cfg.formation_distance,
            v_max=self.limits.v_max,
            dt=cfg.dt,
            success=success,
            failure=failure,
            shaping_gamma=self._shaping_gamma,
            formation_cost=cfg.formation_cost,
            previous_leader_distances=self._leader_dist,
            formation_tolerance=cfg.formation_tolerance,
            formation_shaping_weight=self._formation_shaping,
            formation_shaping_gamma=cfg.shaping_gamma,
            velocity_term_in_tolerance_only=cfg.velocity_term_in_tolerance_only,
            follower_shared_weight=cfg.follower_shared_weight,
            leader_formation_weight=cfg.leader_formation_weight,
            leader_velocity_term=cfg.leader_velocity_term,
        )
        self._target_dist = d_now
        self._leader_dist = leader_d
        clipped = np.minimum(np.maximum(action, -1.0), 1.0)
        self._metrics.update(
            bool((np.abs(leader_d - cfg.formation_distance) <= self._formation_tol).all()),
            float(speed[0]),
            float(seg_len[0]),
            float(np.einsum("ij,ij->", clipped, clipped)) / clipped.size,
        )
        self.history.record(pos)
        terminated = failure or success
        truncated = (not terminated) and self._t >= cfg.max_steps
        info: dict = {"reward_terms": terms}
        if terminated or truncated:
            cause = (
                "collision" if collided else "out_of_bounds" if out_of_bounds else "success" if success else "timeout"
            )
            detail = self._end_detail(collided, bool(hit_building.any()), out_of_bounds, walls)
            # Who failed, by the same precedence as the cause: the colliders, else the UAVs outside the airspace.
            failed = collider if collided else outside if out_of_bounds else np.zeros(cfg.n_agents, dtype=bool)
            end_agents = tuple(self.possible_agents[i] for i in np.flatnonzero(failed))
            info["is_success"] = success
            info["end_detail"] = detail
            info["end_agents"] = end_agents
            info["episode_metrics"] = self._metrics.result(cause, detail, end_agents)
            self.history.end_cause = cause
            self.agents = []
        obs = self._observe(box_d, rel, dist)
        return obs, rewards, terminated, truncated, info

    # ------------------------------------------------------------------ internals
    def _check_finite(self, action: np.ndarray) -> None:
        """Refuse NaN/inf actions before they turn the state (and every later observation) into NaN."""
        finite = np.isfinite(action).all(axis=1)
        if not finite.all():
            bad = [self.possible_agents[i] for i in np.flatnonzero(~finite)]
            raise ValueError(
                f"non-finite action (NaN or inf) for agent(s) {bad}: {action[~finite].tolist()}; actions must "
                "be finite numbers in [-1, 1] (check the policy's output, e.g. for a diverged network)"
            )

    def _end_detail(self, collided: bool, hit_building: bool, out_of_bounds: bool, walls: np.ndarray) -> str:
        """What ended the episode (see :data:`~urban_uav.metrics.END_DETAILS`); "" for a success or timeout."""
        if collided:
            return "building" if hit_building else "uav"
        if out_of_bounds:
            # x_min, x_max, y_min, y_max, floor, ceiling (walls is 2-D, so any(axis=0) gives an array)
            exits = cast(np.ndarray, (walls < 0.0).any(axis=0))
            return "floor" if exits[4] else "ceiling" if exits[5] else "wall"
        return ""

    def _draw_scenario(self, rng: np.random.Generator) -> Scenario:
        cfg = self.config
        return generate_scenario(
            rng,
            self.airspace,
            n_buildings=cfg.n_buildings,
            footprint_range=cfg.building_footprint,
            height_range=cfg.building_height,
            corridor_fraction=cfg.corridor_fraction,
            start_wall_clearance=cfg.start_wall_clearance,
            start_altitude=cfg.start_altitude,
            target_distance_range=cfg.target_distance,
            target_altitude_range=cfg.target_altitude,
            start_keepout=cfg.start_keepout,
            target_keepout=cfg.target_keepout,
            path_clearance=cfg.safe_distance,
            street_width=cfg.street_width,
        )

    def _pairwise(self) -> tuple[np.ndarray, np.ndarray]:
        """rel[i, j] = p_j - p_i (N, N, 3) and distances with an infinite diagonal (N, N)."""
        rel = self._pos[None, :, :] - self._pos[:, None, :]
        dist = np.sqrt(np.einsum("ijk,ijk->ij", rel, rel))
        np.fill_diagonal(dist, np.inf)
        return rel, dist

    def _build_obs_buffers(self) -> None:
        """Raw-feature buffer and the affine map (scale, offset) that normalizes it to [-1, 1].

        Features are written raw (metres, m/s, rad) into fixed columns and normalized with one
        multiply-add, which keeps the per-step operation count low.
        """
        cfg, lay = self.config, self.obs_layout
        n, k_max = cfg.n_agents, cfg.max_neighbors
        self._n_nb = min(n - 1, k_max)
        scale, offset = lay.normalization(cfg)
        self._obs_scale, self._obs_offset = scale, offset
        self._raw = np.zeros((n, lay.obs_dim))
        self._raw_nb = self._raw[:, lay.neighbors].reshape(n, k_max, NEIGHBOR_FEATURES)
        assert np.shares_memory(self._raw_nb, self._raw)  # a view, so writes land in _raw
        self._raw_nb[:, : self._n_nb, 6] = 1.0  # neighbour masks: the count never changes
        self._raw[:, lay.role] = self._role[:, None]
        # Vectors rotated into the heading frame: ref, slot, ref velocity, then k positions, k velocities.
        self._vecs = np.zeros((n, 3 + 2 * self._n_nb, 3))

    def _own_raw(self, out: np.ndarray) -> None:
        """Write position, speed, sin/cos heading and pitch (un-normalized) into ``out[:, :7]``."""
        out[:, 0:3] = self._pos
        out[:, 3] = self._speed
        out[:, 4] = np.sin(self._heading)
        out[:, 5] = np.cos(self._heading)
        out[:, 6] = self._pitch

    def _observe(self, box_d: np.ndarray, rel: np.ndarray, dist: np.ndarray) -> np.ndarray:
        cfg, lay = self.config, self.obs_layout
        assert self.scenario is not None  # set by reset_arrays before its first observation
        raw, vecs, k = self._raw, self._vecs, self._n_nb
        pos, vel, n = self._pos, self._vel, cfg.n_agents
        self._own_raw(raw)
        s, c = raw[:, 4:5], raw[:, 5:6]

        # Reference vectors in the world frame: (target | leader), formation slot, relative velocity.
        vecs[0, 0] = self.scenario.target - pos[0]
        vecs[1:, 0] = rel[1:, 0]
        c0, s0 = c[0, 0], s[0, 0]
        sx, sy = self._slots[:, 0], self._slots[:, 1]
        vecs[1:, 1, 0] = pos[0, 0] + c0 * sx - s0 * sy - pos[1:, 0]
        vecs[1:, 1, 1] = pos[0, 1] + s0 * sx + c0 * sy - pos[1:, 1]
        vecs[1:, 1, 2] = rel[1:, 0, 2]
        vecs[0, 2] = vel[1:].sum(axis=0) / (n - 1) - vel[0]
        vecs[1:, 2] = vel[0] - vel[1:]
        # Neighbours, nearest first (the infinite diagonal sorts the agent itself last).
        order = np.argsort(dist, axis=1)[:, :k]
        vecs[:, 3 : 3 + k] = rel[self._rows, order]
        vecs[:, 3 + k :] = vel[order] - vel[:, None]

        ref = raw[:, lay.ref]
        ref[:, [3, 7]] = np.sqrt(np.einsum("nvk,nvk->nv", vecs[:, :2], vecs[:, :2]))
        x, y = vecs[..., 0], vecs[..., 1]
        rotated = np.empty_like(vecs)
        rotated[..., 0] = c * x + s * y
        rotated[..., 1] = c * y - s * x
        rotated[..., 2] = vecs[..., 2]
        ref[:, 0:3] = rotated[:, 0]
        ref[:, 4:7] = rotated[:, 1]
        ref[:, 8:11] = rotated[:, 2]
        nb = self._raw_nb
        nb[:, :k, 0:3] = rotated[:, 3 : 3 + k]
        nb[:, :k, 3:6] = rotated[:, 3 + k :]

        # Range sensor: the fan turns with the heading (a yaw-stabilized sensor).
        world_az = self._ray_az + self._heading[:, None]
        dirs = self._dirs
        dirs[..., 0] = self._ray_cos_el * np.cos(world_az)
        dirs[..., 1] = self._ray_cos_el * np.sin(world_az)
        raw[:, lay.rays] = cast_rays(
            pos,
            dirs,
            self._box_min,
            self._box_max,
            box_d < cfg.ray_range,
            self.airspace.z_min,
            self.airspace.z_max,
            cfg.ray_range,
        )
        raw[:, lay.walls] = self.airspace.wall_distances(pos)
        if lay.formation_error:
            error = (ref[1:, 3] - cfg.formation_distance) * (1.0 / cfg.formation_distance)
            raw[1:, lay.formation.start] = error
            raw[0, lay.formation.start] = error.mean()
        obs = raw * self._obs_scale
        obs += self._obs_offset
        if cfg.relative_scale is not None:
            lay.squash_relative(obs, cfg.relative_scale)
        np.minimum(np.maximum(obs, -1.0, out=obs), 1.0, out=obs)
        return obs.astype(np.float32)


def aec_factories(parallel_env: Callable[..., ParallelEnv]) -> tuple[Callable[..., AECEnv], Callable[..., AECEnv]]:
    """PettingZoo's ``raw_env`` and ``env`` of a task module, made from its ``parallel_env``.

    :param parallel_env: the module's ``parallel_env(**kwargs)``.
    :return: ``raw_env(**kwargs)`` (the AEC form, ``parallel_to_aec``) and ``env(**kwargs)`` (the same in
        PettingZoo's order-enforcing checks).
    """

    def raw_env(**kwargs) -> AECEnv:
        """The AEC form without PettingZoo's checking wrappers.

        :param kwargs: env settings.
        """
        return parallel_to_aec(parallel_env(**kwargs))

    def env(**kwargs) -> AECEnv:
        """The AEC form (``parallel_to_aec``) wrapped in PettingZoo's order-enforcing checks.

        :param kwargs: env settings.
        """
        return wrappers.OrderEnforcingWrapper(raw_env(**kwargs))

    return raw_env, env
