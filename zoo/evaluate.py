"""Evaluate a trained run (or the scripted planner) on the fixed evaluation seeds, rl-zoo's ``enjoy`` for the
paper's metrics.

Entry script of :mod:`pemaddpg_zoo.evaluate` (``python zoo/evaluate.py --help``).
"""

from pemaddpg_zoo.evaluate import main

if __name__ == "__main__":
    main()
