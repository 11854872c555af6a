"""Process settings that keep long CPU trainings fast and small: glibc's mmap threshold, denormal flushing."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import shutil
import sys
import warnings
from collections.abc import Iterator

import torch as th

#: The update's numeric precisions.
PRECISIONS = ("fp32", "bf16")

#: glibc's default ``M_MMAP_THRESHOLD`` (128 KiB), pinned so that glibc stops raising it.
MMAP_THRESHOLD_BYTES = 128 * 1024
_M_MMAP_THRESHOLD = -3  # from glibc's malloc.h
_mmap_threshold_pinned = False


def pin_malloc_mmap_threshold(threshold: int = MMAP_THRESHOLD_BYTES) -> bool:
    """
    Fix glibc's mmap threshold so that freed tensor memory goes back to the system.

    glibc raises its mmap threshold to the size of each freed mmapped block (up to 32 MiB); from then on
    the update's large temporaries come from the heap, which fragments: with fused Adam, resident
    memory grew by ~0.75 MB per update (3.7 GB after 3 000 updates on mpe2 simple_spread), and stayed
    flat at 410 MB with the threshold fixed at its default of 128 KiB (the same speed, measured side by
    side). It is a process-wide setting, made once; a no-op where the C library is not glibc.

    :param threshold: the threshold in bytes
    :return: whether glibc accepted it (``False`` on other C libraries)
    """
    global _mmap_threshold_pinned
    if _mmap_threshold_pinned:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl and others have no mallopt
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    _mmap_threshold_pinned = bool(mallopt(_M_MMAP_THRESHOLD, threshold))
    return _mmap_threshold_pinned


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
