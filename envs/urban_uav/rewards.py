"""Per-agent reward terms of the urban inspection task and their weights."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from urban_uav.dynamics import wrap_angle
from urban_uav.settings import coerce_settings

__all__ = [
    "FORMATION_COSTS",
    "TERM_NAMES",
    "RewardWeights",
    "compute_rewards",
    "follower_max_gamma",
    "leader_max_gamma",
    "formation_potential",
    "terms_dict",
]

#: Names of the terms in ``info["reward_terms"]``, in this order; their values sum to the reward.
TERM_NAMES = ("time", "boundary", "obstacle", "target", "formation", "velocity", "team", "success", "failure")
#: The shapes of the followers' formation cost (the env's ``formation_cost``; see :func:`compute_rewards`).
FORMATION_COSTS = ("capped", "saturating", "closing")


@dataclass(frozen=True)
class RewardWeights:
    """Weights and magnitudes of the reward terms (each term is reported already weighted).

    Per step and agent: ``time`` (``-time_penalty``), ``boundary`` (in [-1, 0], within the wall
    margin), ``obstacle`` (in [-1, 0], closer than the safety distance to a building or UAV),
    ``target`` (leader only: the progress ``(d_prev - d_now) / (v_max dt)`` in [-1, 1]; not
    potential-based, its sum is a distance cost; the env's ``progress_shaping="potential"`` makes it
    ``gamma phi(s') - phi(s)``, see :func:`compute_rewards`), ``formation`` (followers only:
    in [-1, 0]; capped, saturating or closing, see :func:`compute_rewards`), ``velocity`` (speed/heading
    agreement, in [-1, 0]) and ``team`` (every agent, 0 in task v0: ``team * (clip(progress / (v_max
    dt), -1, 1) - 1) / 2`` in [-team, 0], a cost every agent pays while the leader does not close in on
    the target at top speed: team/2 per step while it hovers or circles, so flying to the target beats
    hovering for followers too). At the end:
    ``success_bonus`` to every agent when the leader reaches the target and ``failure_penalty``
    subtracted from every agent on a collision or on leaving the airspace.

    The bound that keeps the task meaningful: the worst step costs
    ``B = time * time_penalty + boundary + obstacle + max(target, formation) + velocity + team`` (3.51
    with the defaults, 0.91 with task v1's), so the discounted sum of per-step costs never exceeds
    ``B / (1 - gamma)``. Ending an episode early by crashing never pays as long as
    ``B / (1 - gamma) < failure * failure_penalty``, i.e. ``gamma < 1 - B / (failure * failure_penalty)``
    (0.9649 with the defaults, where the paper's gamma 0.95 gives 70.2 < 100; 0.9909 with task v1's
    weights). If you raise gamma, raise ``failure_penalty`` or lower the per-step weights accordingly;
    :meth:`max_gamma` gives the limit.

    :param time: weight of the per-step time penalty.
    :param boundary: weight of the wall-proximity penalty.
    :param obstacle: weight of the obstacle-proximity penalty.
    :param target: weight of the leader's progress term.
    :param formation: weight of the followers' formation-distance penalty.
    :param velocity: weight of the velocity-cooperation penalty (0.5 by default).
    :param team: weight of the team-shared cost on the leader's lack of progress (0 by default).
    :param success: weight of the team success bonus.
    :param failure: weight of the team failure penalty.
    :param time_penalty: magnitude of the time penalty per step (0.01).
    :param success_bonus: magnitude of the success bonus (100).
    :param failure_penalty: magnitude of the failure penalty (100).
    """

    time: float = 1.0
    boundary: float = 1.0
    obstacle: float = 1.0
    target: float = 1.0
    formation: float = 1.0
    velocity: float = 0.5
    team: float = 0.0
    success: float = 1.0
    failure: float = 1.0
    time_penalty: float = 0.01
    success_bonus: float = 100.0
    failure_penalty: float = 100.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"reward_weights.{f.name} must be finite and >= 0, got {value!r}")

    @classmethod
    def coerce(cls, value: RewardWeights | dict | None) -> RewardWeights:
        """Accept an instance, a dict of overrides, or None (the defaults).

        :param value: what the user passed as ``reward_weights``.
        """
        return coerce_settings(cls, value, "reward_weights")

    def per_step_bound(self) -> float:
        """Largest cost one step can impose on one agent (3.51 with the defaults)."""
        return (
            self.time * self.time_penalty
            + self.boundary
            + self.obstacle
            + max(self.target, self.formation)
            + self.velocity
            + self.team
        )

    def max_gamma(self) -> float:
        """Largest discount for which crashing at once never beats surviving (see class doc)."""
        return 1.0 - self.per_step_bound() / max(self.failure * self.failure_penalty, 1e-12)


def compute_rewards(
    w: RewardWeights,
    *,
    wall_distance: np.ndarray,
    obstacle_distance: np.ndarray,
    target_distance: tuple[float, float],
    leader_distances: np.ndarray,
    speed: np.ndarray,
    heading: np.ndarray,
    boundary_margin: float,
    safe_distance: float,
    formation_distance: float,
    v_max: float,
    dt: float,
    success: bool,
    failure: bool,
    shaping_gamma: float | None = None,
    formation_cost: str = "capped",
    previous_leader_distances: np.ndarray | None = None,
    formation_tolerance: float = 0.1,
    formation_shaping_weight: float | None = None,
    formation_shaping_gamma: float = 0.99,
    velocity_term_in_tolerance_only: bool = False,
    follower_shared_weight: float = 1.0,
    leader_formation_weight: float = 0.0,
    leader_velocity_term: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Rewards of every agent (row 0 the leader) and their weighted terms.

    :param w: the weights.
    :param wall_distance: distance to the nearest wall/floor/ceiling per agent, shape (N,).
    :param obstacle_distance: distance to the nearest building surface or other UAV, shape (N,).
    :param target_distance: the leader's distance to the target before and after the step, m.
    :param leader_distances: each follower's distance to the leader, shape (N - 1,).
    :param speed: speeds, shape (N,).
    :param heading: headings, shape (N,).
    :param boundary_margin: the wall margin m.
    :param safe_distance: the minimum safety distance d_safe.
    :param formation_distance: the formation distance d_form.
    :param v_max: top speed.
    :param dt: time step.
    :param success: the leader reached the target this step.
    :param failure: a collision or an airspace exit happened this step.
    :param shaping_gamma: None: the ``target`` term is the clipped progress ``(d_prev - d_now) /
        (v_max dt)`` (task v0's default). A discount: the potential-based ``gamma phi(s') - phi(s)`` with
        ``phi = -d / (v_max dt)`` and ``phi = 0`` at a terminal state (success or failure); with the
        learner's gamma equal to it the term adds ``-phi(s_0)`` to every return and leaves the best
        policy unchanged (Ng, Harada and Russell, 1999).
    :param formation_cost: the followers' ``formation`` term with ``x = |d - d_form| / d_form``: ``"capped"``
        ``-w min(x, 1)`` (task v0 and v1), flat beyond ``x = 1``, where a follower that has fallen behind
        gains nothing by closing in; ``"saturating"`` ``-w x / (1 + x)``, the same bound ``w`` (so the same
        :meth:`RewardWeights.max_gamma`) and a slope ``w / (1 + x)^2`` at any distance; ``"closing"``
        ``-w (1 - p) / 2`` with ``p = 1`` within the tolerance (``x <= formation_tolerance``) and else the
        follower's closing rate on its formation error, ``p = clip((x_prev - x) d_form / (v_max dt), -1, 1)``:
        the leader's ``team`` cost made the follower's own. A follower pays ``w / 2`` per step for holding any
        error outside the tolerance, nothing inside it, nothing while closing at top speed and ``w`` while
        falling away at it: an immediate signal at any distance and a step of ``w / 2`` at the tolerance's
        edge (the capped cost's there is ``0.1 w``). The same bound ``w``.
    :param previous_leader_distances: each follower's distance to the leader before the step, shape
        (N - 1,); needed by ``formation_cost="closing"``.
    :param formation_tolerance: the relative tolerance on d_form within which ``"closing"`` costs nothing (and,
        with ``velocity_term_in_tolerance_only``, outside which a follower's ``velocity`` term is 0).
    :param formation_shaping_weight: None: no shaping (tasks v0-v2). A weight ``k``: every follower's
        ``formation`` term adds the potential-based ``gamma phi(s') - phi(s)`` with
        ``phi = -k max(x - formation_tolerance, 0)``, ``x = |d - d_form| / d_form`` (the formation error beyond
        the tolerance, in units of d_form) and ``phi = 0`` at a terminal state (success or failure; a truncation
        is not one, the learner bootstraps through it). Its discounted sum over an episode telescopes to
        ``gamma^T phi(s_T) - phi(s_0)``, so with the learner's gamma equal to ``formation_shaping_gamma`` it
        leaves the best policy of the unshaped reward unchanged (Ng, Harada and Russell, 1999) while giving the
        formation cost a slope in distance: closing ``Delta`` metres pays about ``k Delta / d_form``. Needs
        ``previous_leader_distances``.
    :param formation_shaping_gamma: the gamma of the formation shaping; set it to your algorithm's.
    :param velocity_term_in_tolerance_only: a follower's ``velocity`` term (agreement with the leader's speed and
        heading) applies only while it is within the formation tolerance (``x <= formation_tolerance``) and is 0
        outside, where matching the leader's speed would mean not catching up. The leader's term is unchanged.
    :param follower_shared_weight: multiplies the team-shared ``time``, ``team`` and ``success`` terms in the
        followers' rewards (1: tasks v0-v2); the leader's are unchanged, and so is the ``failure`` penalty of
        every agent (it bounds :meth:`RewardWeights.max_gamma`, see :func:`follower_max_gamma`).
    :param leader_formation_weight: ``c``: the leader's ``formation`` term is ``c`` times the mean of the
        followers' ``formation`` terms (their cost and, with ``formation_shaping_weight``, their shaping), so
        that the leader pays for a broken formation (0: tasks v0-v3's defaults, the leader has no such term).
    :param leader_velocity_term: the leader's ``velocity`` term (agreement with the followers' mean speed and
        heading; True in every task version); False drops it, e.g. to make room in the leader's per-step bound
        for ``leader_formation_weight`` (:func:`leader_max_gamma`).
    :return: (rewards (N,), weighted terms (len(TERM_NAMES), N), rows in :data:`TERM_NAMES` order).
    """
    n = speed.shape[0]
    terms = np.zeros((len(TERM_NAMES), n))
    terms[0] = -w.time * w.time_penalty
    # Ufunc min/max instead of np.clip: the arrays are tiny and the wrapper overhead dominates.
    terms[1] = -w.boundary * np.minimum(np.maximum(1.0 - wall_distance / boundary_margin, 0.0), 1.0)
    terms[2] = -w.obstacle * np.minimum(np.maximum(1.0 - obstacle_distance / safe_distance, 0.0), 1.0)
    d_prev, d_now = target_distance
    progress = min(max((d_prev - d_now) / (v_max * dt), -1.0), 1.0)
    if shaping_gamma is None:
        terms[3, 0] = w.target * progress
    else:
        phi_now = 0.0 if (success or failure) else -d_now / (v_max * dt)
        terms[3, 0] = w.target * (shaping_gamma * phi_now + d_prev / (v_max * dt))
    deviation = np.abs(leader_distances - formation_distance) * (1.0 / formation_distance)
    if formation_cost == "capped":
        terms[4, 1:] = -w.formation * np.minimum(deviation, 1.0)
    elif formation_cost == "saturating":
        terms[4, 1:] = -w.formation * deviation / (1.0 + deviation)
    elif formation_cost == "closing":
        if previous_leader_distances is None:
            raise ValueError("formation_cost='closing' needs previous_leader_distances")
        deviation_prev = np.abs(previous_leader_distances - formation_distance) * (1.0 / formation_distance)
        rate = (deviation_prev - deviation) * (formation_distance / (v_max * dt))
        closing = np.where(deviation <= formation_tolerance, 1.0, np.minimum(np.maximum(rate, -1.0), 1.0))
        terms[4, 1:] = -0.5 * w.formation * (1.0 - closing)
    else:
        raise ValueError(f"formation_cost must be one of {FORMATION_COSTS}, got {formation_cost!r}")
    if formation_shaping_weight is not None:
        if previous_leader_distances is None:
            raise ValueError("formation_shaping_weight needs previous_leader_distances")
        deviation_prev = np.abs(previous_leader_distances - formation_distance) * (1.0 / formation_distance)
        potential_prev = formation_potential(deviation_prev, formation_tolerance, formation_shaping_weight)
        if success or failure:
            potential_now = np.zeros_like(potential_prev)
        else:
            potential_now = formation_potential(deviation, formation_tolerance, formation_shaping_weight)
        terms[4, 1:] += formation_shaping_gamma * potential_now - potential_prev
    if leader_formation_weight:
        terms[4, 0] = leader_formation_weight * terms[4, 1:].mean()
    # Leader: against the followers' mean speed and circular-mean heading; follower: against the leader.
    v_ref = np.full(n, speed[0])
    psi_ref = np.full(n, heading[0])
    v_ref[0] = speed[1:].sum() / (n - 1)
    psi_ref[0] = np.arctan2(np.sin(heading[1:]).sum(), np.cos(heading[1:]).sum())
    mismatch = np.abs(speed - v_ref) * (1.0 / v_max) + np.abs(wrap_angle(heading - psi_ref)) * (1.0 / np.pi)
    terms[5] = -0.5 * w.velocity * mismatch
    if velocity_term_in_tolerance_only:
        terms[5, 1:] = np.where(deviation <= formation_tolerance, terms[5, 1:], 0.0)
    if not leader_velocity_term:
        terms[5, 0] = 0.0
    if w.team:
        terms[6] = 0.5 * w.team * (progress - 1.0)
    if success:
        terms[7] = w.success * w.success_bonus
    if failure:
        terms[8] = -w.failure * w.failure_penalty
    if follower_shared_weight != 1.0:
        terms[[0, 6, 7], 1:] *= follower_shared_weight
    return terms.sum(axis=0), terms


def formation_potential(deviation: np.ndarray, formation_tolerance: float, weight: float) -> np.ndarray:
    """The followers' formation potential ``phi = -k max(x - tol, 0)`` of ``formation_shaping_weight`` ``k``.

    :param deviation: each follower's relative formation error ``x = |d - d_form| / d_form``.
    :param formation_tolerance: the relative tolerance ``tol`` (within it the potential is 0).
    :param weight: ``k``, the shaping reward per d_form of error closed.
    """
    return -weight * np.maximum(deviation - formation_tolerance, 0.0)


def follower_max_gamma(w: RewardWeights, follower_shared_weight: float = 1.0) -> float:
    """:meth:`RewardWeights.max_gamma` of a follower whose shared terms are scaled by ``follower_shared_weight``.

    A follower's worst step costs ``B_f = s (time * time_penalty + team) + boundary + obstacle + formation +
    velocity`` (no ``target`` term; 0.45 + 0.41 s with task v1's weights) against the unscaled failure
    penalty, so for ``s <= 1`` the bound is never below the team's :meth:`RewardWeights.max_gamma` (with task
    v1's weights 0.9914 at ``s = 1`` and 0.9951 at ``s = 0.1``, against the team's 0.9909). Scaling the failure
    penalty by ``s`` too would give ``1 - B_f / (s * failure * failure_penalty)``, 0.951 at ``s = 0.1``: crashing
    would pay at gamma 0.99.

    :param w: the weights.
    :param follower_shared_weight: the multiplier ``s`` on the followers' ``time``, ``team`` and ``success``.
    """
    s = follower_shared_weight
    bound = s * (w.time * w.time_penalty + w.team) + w.boundary + w.obstacle + w.formation + w.velocity
    return 1.0 - bound / max(w.failure * w.failure_penalty, 1e-12)


def leader_max_gamma(
    w: RewardWeights, leader_formation_weight: float = 0.0, leader_velocity_term: bool = True
) -> float:
    """:meth:`RewardWeights.max_gamma` of the leader with ``leader_formation_weight`` and ``leader_velocity_term``.

    The leader's worst step costs ``B_L = time * time_penalty + boundary + obstacle + target + velocity + team +
    c * formation`` (the followers' closing cost is at most ``formation`` per step; their potential shaping
    telescopes, so it never changes whether crashing pays), with ``velocity`` left out when
    ``leader_velocity_term`` is False. With task v1's weights: 0.9909 at ``c = 0``, 0.9894 at ``c = 1`` with the
    velocity term and 0.9904 without it.

    :param w: the weights.
    :param leader_formation_weight: ``c``, the leader's share of the followers' mean ``formation`` term.
    :param leader_velocity_term: whether the leader keeps its ``velocity`` term.
    """
    bound = w.time * w.time_penalty + w.boundary + w.obstacle + w.target + w.team
    bound += leader_formation_weight * w.formation + (w.velocity if leader_velocity_term else 0.0)
    return 1.0 - bound / max(w.failure * w.failure_penalty, 1e-12)


def terms_dict(terms: np.ndarray, index: int) -> dict[str, float]:
    """One agent's weighted terms as ``{name: value}`` (the form of ``info["reward_terms"]``).

    :param terms: the array returned by :func:`compute_rewards`.
    :param index: the agent's row (0 the leader).
    """
    return dict(zip(TERM_NAMES, terms[:, index].tolist()))
