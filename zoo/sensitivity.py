"""Sensitivity of PE-MADDPG to its hyperparameters (the paper's section 5.2), as Optuna studies.

Entry script of :mod:`pemaddpg_zoo.sensitivity` (``python zoo/sensitivity.py --help``).
"""

import sys

from pemaddpg_zoo.sensitivity import cli

if __name__ == "__main__":
    sys.exit(cli())
