"""PettingZoo-style module of the urban inspection task, version 3: version 2 with the followers' reward reshaped.

Task v2 (:mod:`urban_uav.urban_inspection_v2`) with the same city, UAVs, limits, airspace, formation,
observations, metrics, 1000-step limit and reward weights (:data:`REWARD_WEIGHTS`); the dynamics are
untouched, so the :class:`~urban_uav.planner.ScriptedPlanner` flies v3 exactly as v2. Only the followers'
rewards change (results/formation_v3/README.md: on v2 the learned followers' own terms are 0.5-2 % of their
return's variance, the closing cost has no slope in distance, and above the leader's speed the velocity term
takes back two thirds of what closing pays). Each change is an env keyword (:data:`SETTINGS`), so that
``formation_shaping=False, velocity_term_in_tolerance_only=False`` gives v2 back bit for bit:

- ``formation_shaping=True`` (the default): each follower's ``formation`` term adds the potential-based
  ``F = gamma phi(s') - phi(s)``, ``phi = -k max(x - tol, 0)`` with ``x = |d - d_form| / d_form`` its distance
  error to the leader (the quantity of the closing cost and of FKR), ``tol = formation_tolerance`` (0.1),
  ``k = formation_shaping_weight`` (0.9) and ``gamma = shaping_gamma`` (0.99, set it to the learner's). Closing
  100 m of error is worth ``0.9 * 100 / 300 = 0.30``, four steps of v2's closing cost (``w / 2 = 0.075`` per
  step while the error is held); closing at 9 m/step (the closing cost's top rate) pays 0.027 per step on top
  of it, and a follower 500 m beyond the tolerance that catches up gains 1.5 in all. ``phi = 0`` at a terminal
  state (success or failure), as for the leader's potential shaping; a truncation is not terminal (the learner
  bootstraps through it). The discounted sum of ``F`` over an episode is ``gamma^T phi(s_T) - phi(s_0)``
  (``phi(s_0) = 0``: every episode starts in formation), so with the learner's gamma equal to ``shaping_gamma``
  the best policy of the unshaped reward is unchanged (Ng, Harada and Russell, 1999). A crash collects at
  most ``k max(-phi)`` = 7.5 (error ~2.5 km across the airspace) at once, far below the failure penalty 100;
  the env refuses settings where it is not.
- ``velocity_term_in_tolerance_only=True`` (the default): a follower's ``velocity`` term (agreement with the
  leader's speed and heading, ``-0.05 (|v - v_L| / 18 + |psi - psi_L| / pi)``) applies only while
  ``x <= tol`` and is 0 outside, where matching the leader's speed means not catching up. The leader's own
  velocity term (against the followers' mean) is unchanged.
- ``follower_shared_weight=s`` (default 1.0, as in v0-v2; pilots try e.g. 0.1): multiplies the team-shared
  ``time`` (-0.01), ``team`` (down to -0.4 per step) and ``success`` (+100) terms in the followers' rewards;
  the leader's reward is unchanged. The ``failure`` penalty (-100) stays whole for every agent: a follower's
  worst step costs ``B_f = 0.45 + 0.41 s`` against it, so its
  :func:`~urban_uav.rewards.follower_max_gamma` is ``1 - B_f / 100`` = 0.9914 at ``s = 1`` and 0.9951 at
  ``s = 0.1``, never below the team's 0.9909 (``s`` above 1 is refused). Scaling the failure penalty by ``s``
  as well would give ``1 - B_f / (100 s)`` = 0.951 at ``s = 0.1``: crashing would pay a follower at gamma 0.99.
  The shaping ``F`` does not enter ``B_f``: it telescopes, so it never changes whether crashing pays.
- ``leader_formation_weight=c`` (default 0, as in v0-v2) with ``leader_velocity_term`` (default True): the
  leader's ``formation`` term becomes ``c`` times the followers' mean ``formation`` term (closing cost and
  shaping), so that the leader pays for a broken formation as the planner's leader slows for a lagging
  follower; ``leader_velocity_term=False`` drops the leader's weaker speed-agreement term, which keeps the
  leader's :func:`~urban_uav.rewards.leader_max_gamma` at 0.9904 for ``c = 1`` (0.9894 with it: refused).
- ``formation_error_observation`` (default False, as in v0-v2): one more observation column, a follower's
  signed distance error ``(d - d_form) / d_form`` to the leader over 3 (the slot vector, squashed with 100 m,
  moves 0.02 per 100 m at the learned followers' 600 m error), the followers' mean for the leader.

No reward term calls the planner. ``parallel_env(**kwargs)`` builds the ParallelEnv, ``env(**kwargs)`` its AEC
form; every :class:`~urban_uav.config.EnvConfig` field is still a keyword.
"""

from __future__ import annotations

from urban_uav.urban_inspection import aec_factories
from urban_uav.urban_inspection_v2 import REWARD_WEIGHTS, UrbanInspectionV2Env
from urban_uav.urban_inspection_v2 import SETTINGS as V2_SETTINGS

__all__ = ["REWARD_WEIGHTS", "SETTINGS", "UrbanInspectionV3Env", "env", "parallel_env", "raw_env"]

#: The settings of task v3: v2's and the followers' reward settings (the shared weight stays 1.0 by default).
SETTINGS = {
    **V2_SETTINGS,
    "formation_shaping": True,
    "formation_shaping_weight": 0.9,
    "velocity_term_in_tolerance_only": True,
    "follower_shared_weight": 1.0,
}


class UrbanInspectionV3Env(UrbanInspectionV2Env):
    """:class:`~urban_uav.urban_inspection_v2.UrbanInspectionV2Env` with task v3's settings as defaults.

    :param kwargs: any field of :class:`~urban_uav.config.EnvConfig`; ``reward_weights`` as a dict
        overrides single fields of :data:`REWARD_WEIGHTS`.
    """

    metadata = {**UrbanInspectionV2Env.metadata, "name": "urban_inspection_v3"}
    settings = SETTINGS


def parallel_env(**kwargs) -> UrbanInspectionV3Env:
    """Task v3 as a :class:`pettingzoo.ParallelEnv`.

    :param kwargs: env settings, e.g. ``follower_shared_weight=0.1, render_mode=None``.
    """
    return UrbanInspectionV3Env(**kwargs)


raw_env, env = aec_factories(parallel_env)
