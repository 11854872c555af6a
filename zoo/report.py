"""Tables, figures and the markdown report of a comparison study (paper sections 5.1, 5.3, 5.4, 5.6).

Entry script of :mod:`pemaddpg_zoo.report` (``python zoo/report.py --help``).
"""

from pemaddpg_zoo.report import main

if __name__ == "__main__":
    main()
