"""The zoo of sb3-pemaddpg: training, evaluation, Optuna search and export, rl-baselines3-zoo style (installed
with the package; its dependencies are the ``[zoo]`` extra). ``zoo/<script>.py`` are the entry scripts,
``python zoo/train.py --help`` and so on; the modules here are importable: ``from pemaddpg_zoo import train``.
The paper's pipeline (``zoo/paper/``) and the benchmarks (``zoo/benchmarks/``) are scripts over this package,
not part of it."""
