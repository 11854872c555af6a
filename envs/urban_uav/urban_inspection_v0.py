"""PettingZoo-style module of the urban inspection task (version 0).

``parallel_env(**kwargs)`` builds the ParallelEnv, ``env(**kwargs)`` its AEC form; every
setting of :class:`~urban_uav.config.EnvConfig` is a keyword argument.
"""

from __future__ import annotations

from pettingzoo.utils import wrappers
from pettingzoo.utils.conversions import parallel_to_aec

from urban_uav.urban_inspection import UrbanInspectionEnv

__all__ = ["UrbanInspectionEnv", "env", "parallel_env", "raw_env"]


def parallel_env(**kwargs) -> UrbanInspectionEnv:
    """The task as a :class:`pettingzoo.ParallelEnv`.

    :param kwargs: env settings, e.g. ``n_followers=2, render_mode=None``.
    """
    return UrbanInspectionEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC form without PettingZoo's checking wrappers.

    :param kwargs: env settings.
    """
    return parallel_to_aec(parallel_env(**kwargs))


def env(**kwargs):
    """The AEC form (``parallel_to_aec``) wrapped in PettingZoo's order-enforcing checks.

    :param kwargs: env settings.
    """
    return wrappers.OrderEnforcingWrapper(raw_env(**kwargs))
