"""Benchmark: the README's Python API against zoo/train.py, env steps per second on the same task.

Entry script of :mod:`pemaddpg_zoo.bench_api_vs_zoo` (``python zoo/bench_api_vs_zoo.py --help``).
"""

from pemaddpg_zoo.bench_api_vs_zoo import main

if __name__ == "__main__":
    main()
