"""Standalone ONNX policies: :func:`~sb3_pemaddpg.deploy.export.export_onnx` (torch) and the torch-free
runtime :class:`~sb3_pemaddpg.deploy.onnx_policy.OnnxPolicy` (numpy and onnxruntime only; this package
imports nothing, so that importing the runtime does not import torch)."""
