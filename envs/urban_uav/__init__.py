"""urban_uav: a 3-D urban low-altitude multi-UAV cooperative inspection task for PettingZoo.

Quick start::

    from urban_uav import urban_inspection_v0, ScriptedPlanner
    env = urban_inspection_v0.parallel_env(n_followers=2)
    obs, infos = env.reset(seed=0)
    planner = ScriptedPlanner(env)
    while env.agents:
        obs, rewards, terminations, truncations, infos = env.step(planner.act(obs))

This package imports only numpy, gymnasium and pettingzoo; matplotlib is loaded by
:mod:`urban_uav.render` when something is drawn.
"""

from urban_uav import urban_inspection_v0, urban_inspection_v1, urban_inspection_v2, urban_inspection_v3
from urban_uav.city import Airspace, City, Scenario
from urban_uav.config import EnvConfig
from urban_uav.dynamics import UAVLimits
from urban_uav.history import EpisodeHistory
from urban_uav.metrics import END_CAUSES, END_DETAILS, aggregate_metrics
from urban_uav.observation import ObservationLayout
from urban_uav.planner import ScriptedPlanner
from urban_uav.rewards import TERM_NAMES, RewardWeights
from urban_uav.urban_inspection import UrbanInspectionEnv

__all__ = [
    "END_CAUSES",
    "END_DETAILS",
    "TERM_NAMES",
    "Airspace",
    "City",
    "EnvConfig",
    "EpisodeHistory",
    "ObservationLayout",
    "RewardWeights",
    "Scenario",
    "ScriptedPlanner",
    "UAVLimits",
    "UrbanInspectionEnv",
    "aggregate_metrics",
    "urban_inspection_v0",
    "urban_inspection_v1",
    "urban_inspection_v2",
    "urban_inspection_v3",
]
