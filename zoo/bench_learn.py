"""Benchmark: what a user sees in a long training: env steps per second and resident memory.

Entry script of :mod:`pemaddpg_zoo.bench_learn` (``python zoo/bench_learn.py --help``).
"""

from pemaddpg_zoo.bench_learn import main

if __name__ == "__main__":
    main()
