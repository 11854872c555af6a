"""Train any zoo algorithm on a PettingZoo parallel env, rl-baselines3-zoo style.

Entry script of :mod:`pemaddpg_zoo.train` (``python zoo/train.py --help``).
"""

import sys

from pemaddpg_zoo.train import cli

if __name__ == "__main__":
    sys.exit(cli())
