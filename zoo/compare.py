"""Run the paper's comparisons (sections 5.1, 5.3, 5.4, 5.6) as a resumable grid and report them.

Entry script of :mod:`pemaddpg_zoo.compare` (``python zoo/compare.py --help``).
"""

import sys

from pemaddpg_zoo.compare import cli

if __name__ == "__main__":
    sys.exit(cli())
