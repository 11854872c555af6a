"""Microseconds per ``step()`` of the urban inspection env under random actions.

Entry script of :mod:`pemaddpg_zoo.bench_env` (``python zoo/bench_env.py --help``).
"""

from pemaddpg_zoo.bench_env import main

if __name__ == "__main__":
    main()
