"""PettingZoo-style module of the urban inspection task, version 2: version 1 with the followers taught to follow.

Task v1 (:mod:`urban_uav.urban_inspection_v1`: commanded altitude, team cost, weights bounded for gamma 0.99,
saturating relative vectors) with two of its optional settings made the defaults (:data:`SETTINGS`):

- ``speed_control="speed"``: the first action is a **commanded speed** (``[-1, 1]`` onto ``[0, 18]`` m/s,
  tracked within the acceleration bound by :class:`~urban_uav.dynamics.SpeedHold`), so a constant action
  cruises where an acceleration action brakes to a standstill;
- ``formation_cost="closing"``: a follower pays ``w / 2`` per step outside the formation tolerance unless it
  closes in on ``d_form`` (nothing at the top closing rate, ``w`` falling away at it) and nothing within the
  tolerance (see :func:`~urban_uav.rewards.compute_rewards`). Under v1's capped cost a follower that had
  fallen 2 d_form behind gained nothing by closing in and left through a wall.

With both, PE-MADDPG from scratch completes 75, 70 and 96 % of the 100 evaluation missions in 3 seeds at
150 000 steps, and warm-started from the planner 97, 98 and 100 % at 15 000 (results/learning_v1/README.md);
the same settings passed to v1 give the same episodes bit for bit, so the runs made as v1 with
``--env-kwargs`` are v2 runs.

The same reward weights (:data:`REWARD_WEIGHTS`, ``max_gamma()`` 0.9909), city, UAVs, limits, airspace and
formation as v1. ``parallel_env(**kwargs)`` builds the ParallelEnv, ``env(**kwargs)`` its AEC form; every
:class:`~urban_uav.config.EnvConfig` field is still a keyword (``speed_control="acceleration"`` and
``formation_cost="capped"`` give v1 back).
"""

from __future__ import annotations

from urban_uav.urban_inspection import aec_factories
from urban_uav.urban_inspection_v1 import REWARD_WEIGHTS, UrbanInspectionV1Env
from urban_uav.urban_inspection_v1 import SETTINGS as V1_SETTINGS

__all__ = ["REWARD_WEIGHTS", "SETTINGS", "UrbanInspectionV2Env", "env", "parallel_env", "raw_env"]

#: The settings of task v2: v1's and the two it adds.
SETTINGS = {**V1_SETTINGS, "speed_control": "speed", "formation_cost": "closing"}


class UrbanInspectionV2Env(UrbanInspectionV1Env):
    """:class:`~urban_uav.urban_inspection_v1.UrbanInspectionV1Env` with task v2's settings as defaults.

    :param kwargs: any field of :class:`~urban_uav.config.EnvConfig`; ``reward_weights`` as a dict
        overrides single fields of :data:`REWARD_WEIGHTS`.
    """

    metadata = {**UrbanInspectionV1Env.metadata, "name": "urban_inspection_v2"}
    settings = SETTINGS


def parallel_env(**kwargs) -> UrbanInspectionV2Env:
    """Task v2 as a :class:`pettingzoo.ParallelEnv`.

    :param kwargs: env settings, e.g. ``n_followers=2, render_mode=None``.
    """
    return UrbanInspectionV2Env(**kwargs)


raw_env, env = aec_factories(parallel_env)
