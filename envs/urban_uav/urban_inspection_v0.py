"""PettingZoo-style module of the urban inspection task (version 0).

``parallel_env(**kwargs)`` builds the ParallelEnv, ``env(**kwargs)`` its AEC form; every
setting of :class:`~urban_uav.config.EnvConfig` is a keyword argument.
"""

from __future__ import annotations

from urban_uav.urban_inspection import UrbanInspectionEnv, aec_factories

__all__ = ["UrbanInspectionEnv", "env", "parallel_env", "raw_env"]


def parallel_env(**kwargs) -> UrbanInspectionEnv:
    """The task as a :class:`pettingzoo.ParallelEnv`.

    :param kwargs: env settings, e.g. ``n_followers=2, render_mode=None``.
    """
    return UrbanInspectionEnv(**kwargs)


raw_env, env = aec_factories(parallel_env)
