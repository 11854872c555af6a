"""Benchmark: milliseconds per PE-MADDPG gradient step, batched agents vs a Python loop over agents.

Entry script of :mod:`pemaddpg_zoo.bench_train_step` (``python zoo/bench_train_step.py --help``).
"""

from pemaddpg_zoo.bench_train_step import main

if __name__ == "__main__":
    main()
