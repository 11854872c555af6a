"""Write a run's model as a small policy-only zip: the networks, without the optimizers' state or any buffer, for
committing a trained model and evaluating it without training.

Entry script of :mod:`pemaddpg_zoo.export_policy` (``python zoo/export_policy.py --help``).
"""

from pemaddpg_zoo.export_policy import main

if __name__ == "__main__":
    main()
