"""mpe2's simple_spread, the third-party task of the baseline tests (mpe2 is a test dependency)."""

from __future__ import annotations

from pettingzoo.utils.env import ParallelEnv


def simple_spread(max_cycles: int = 25) -> ParallelEnv:
    """mpe2's ``simple_spread_v4`` with continuous actions (in ``[0, 1]``) and 3 agents."""
    from mpe2 import simple_spread_v4

    return simple_spread_v4.parallel_env(continuous_actions=True, N=3, max_cycles=max_cycles)
