"""Process settings that keep long CPU trainings fast: denormals flushed, bf16 and compiler checks."""

from __future__ import annotations

import contextlib
import os
import shutil
import warnings
from collections.abc import Iterator

import torch as th

#: The update's numeric precisions.
PRECISIONS = ("fp32", "bf16")


@contextlib.contextmanager
def flush_denormals(enabled: bool = True) -> Iterator[None]:
    """
    Flush denormal (subnormal) floats to zero on the CPU for the duration of the block.

    Adam's moments of weights whose gradient is exactly zero decay into the subnormal range after
    ~800 updates, where every CPU operation on them is ~5x slower (the critic's Adam step went from
    0.66 ms to 4 ms). Torch has no getter for the mode, so the block restores the default (off) when it
    ends. The mode belongs to the calling thread (its floating-point control register): NumPy code in
    the same thread inside the block also flushes denormals to zero.

    :param enabled: ``False`` leaves the mode untouched
    """
    if not enabled:
        yield
        return
    th.set_flush_denormal(True)
    try:
        yield
    finally:
        th.set_flush_denormal(False)


def has_fast_bf16(device: th.device) -> bool:
    """
    :param device: the training device
    :return: whether bf16 matmuls have a hardware path there (CUDA's bf16 support; on the CPU, oneDNN's
        AVX512-BF16/AMX kernels). Without one, bf16 is emulated and slower than fp32 (measured 18x on an
        AVX2 CPU)
    """
    if device.type == "cuda":
        return th.cuda.is_bf16_supported()
    if device.type == "cpu":
        return bool(th.backends.mkldnn.is_available() and th.ops.mkldnn._is_mkldnn_bf16_supported())
    return False


def warn_without_fast_bf16(device: th.device) -> None:
    """Warn (do not refuse: results stay right, only slower) where bf16 has no fast path on ``device``."""
    if not has_fast_bf16(device):
        warnings.warn(
            f"precision='bf16' on {device}, which has no fast bf16 path (no AVX512-BF16/AMX on this CPU, or a GPU "
            "without bf16): the update will be slower than in fp32. Use precision='fp32' here.",
            stacklevel=3,
        )


def check_compiler(device: th.device) -> None:
    """
    Fail early and clearly where ``torch.compile`` cannot work: its CPU backend compiles C++.

    :param device: the training device
    """
    if device.type != "cpu":
        return
    compilers = [os.environ.get("CXX"), "c++", "g++", "clang++"]
    if not any(name and shutil.which(name) for name in compilers):
        raise RuntimeError(
            "compile_losses=True needs a C++ compiler for torch.compile's CPU backend and none was found "
            "(CXX, c++, g++, clang++). Install one (e.g. `apt install g++`) or pass compile_losses=False."
        )
