"""The zoo of sb3-pemaddpg: training, evaluation, comparisons, Optuna sweeps and benchmarks, rl-baselines3-zoo
style (installed with the package; its dependencies are the ``[zoo]`` extra). ``zoo/<script>.py`` are the
entry scripts, ``python zoo/train.py --help`` and so on; the modules here are importable:
``from pemaddpg_zoo import train``."""
