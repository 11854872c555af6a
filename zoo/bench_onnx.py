"""Microseconds per single-observation ``predict``: the exported ONNX actors on ONNX Runtime against the torch
model.

Entry script of :mod:`pemaddpg_zoo.bench_onnx` (``python zoo/bench_onnx.py --help``).
"""

from pemaddpg_zoo.bench_onnx import main

if __name__ == "__main__":
    main()
