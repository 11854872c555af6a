"""Write a run's trained actors as standalone ONNX policies (``sb3_pemaddpg.export_onnx``): the file that goes
onto a UAV, or one joint file of every agent's actor for simulation and evaluation.

Entry script of :mod:`pemaddpg_zoo.export` (``python zoo/export.py --help``).
"""

from pemaddpg_zoo.export import main

if __name__ == "__main__":
    main()
