"""Process settings that keep long CPU trainings fast: one intra-op thread, denormals flushed, bf16 and
compiler checks."""

from __future__ import annotations

import contextlib
import os
import shutil
import warnings
from collections.abc import Iterator

import torch as th

#: The update's numeric precisions.
PRECISIONS = ("fp32", "bf16")


#: torch's intra-op thread count when this module was first imported. ``learn()`` keeps a different count
#: found later: the user chose it with ``torch.set_num_threads``.
_TORCH_STARTUP_THREADS = th.get_num_threads()
#: The count last set by :func:`set_num_threads`: a choice even where it equals torch's default.
_chosen_threads: int | None = None


def denormals_flushed() -> bool:
    """
    :return: whether denormal floats are flushed to zero on the calling thread. Torch has no getter for
        the mode: a subnormal float times one is zero exactly when it is on
    """
    return bool((th.full((1,), 1e-40, dtype=th.float32) * 1.0).item() == 0.0)


@contextlib.contextmanager
def flush_denormals(enabled: bool = True) -> Iterator[None]:
    """
    Flush denormal (subnormal) floats to zero on the CPU for the duration of the block.

    Adam's moments of weights whose gradient is exactly zero decay into the subnormal range after
    ~800 updates, where every CPU operation on them is several times slower. The mode belongs to the
    calling thread (its floating-point control register): NumPy code in the same thread inside the block
    also flushes denormals to zero, and torch's intra-op worker threads keep their own mode (torch cannot
    set it there), which is one reason :func:`training_threads` runs the work on one thread. The
    caller's mode is restored when the block ends.

    :param enabled: ``False`` leaves the mode untouched
    """
    if not enabled:
        yield
        return
    was_flushed = denormals_flushed()
    th.set_flush_denormal(True)
    try:
        yield
    finally:
        th.set_flush_denormal(was_flushed)


def check_num_threads(num_threads: int | None) -> None:
    """
    Refuse a thread count that ``torch.set_num_threads`` cannot take.

    :param num_threads: an int >= 1, or ``None``
    """
    if num_threads is not None and (
        isinstance(num_threads, bool) or not isinstance(num_threads, int) or num_threads < 1
    ):
        raise ValueError(
            f"num_threads must be an int >= 1, or None for one thread unless torch.set_num_threads chose another "
            f"count, got {num_threads!r}."
        )


def set_num_threads(num_threads: int) -> None:
    """
    ``torch.set_num_threads``, recorded as the caller's choice, which ``learn()`` then keeps with
    ``num_threads=None`` even where it equals torch's default count (which plain ``torch.set_num_threads``
    cannot tell apart from no choice).

    :param num_threads: the intra-op thread count (>= 1)
    """
    global _chosen_threads
    check_num_threads(num_threads)
    th.set_num_threads(num_threads)
    _chosen_threads = num_threads


def resolve_num_threads(num_threads: int | None) -> int:
    """
    The intra-op thread count of a CPU training.

    :param num_threads: a count (>= 1), or ``None``: one thread, unless the user chose a count before
        (:func:`set_num_threads`, ``torch.set_num_threads`` to a count other than torch's own default, or
        ``OMP_NUM_THREADS``), which is kept
    :return: the thread count to train with
    """
    check_num_threads(num_threads)
    if num_threads is not None:
        return num_threads
    current = th.get_num_threads()
    if current != _TORCH_STARTUP_THREADS or current == _chosen_threads or os.environ.get("OMP_NUM_THREADS"):
        return current
    return 1


@contextlib.contextmanager
def training_threads(device: th.device, num_threads: int | None = None) -> Iterator[None]:
    """
    Run the block with the intra-op thread count that small networks need on the CPU, then restore the
    caller's count.

    An update of these networks is a chain of small matmuls: torch's default (one thread per core)
    spends more time waking and joining its workers than it saves, takes twice the CPU time, and fights
    other processes for the cores (a loaded 2-core machine trained many times slower than with one
    thread). On other devices the count is left as it is.

    :param device: the training device
    :param num_threads: see :func:`resolve_num_threads`
    """
    if device.type != "cpu":
        yield
        return
    previous = th.get_num_threads()
    th.set_num_threads(resolve_num_threads(num_threads))
    try:
        yield
    finally:
        th.set_num_threads(previous)


@contextlib.contextmanager
def cpu_training_settings(
    device: th.device, num_threads: int | None = None, flush_denormal: bool = True
) -> Iterator[None]:
    """
    What ``learn()`` runs under: :func:`training_threads` and :func:`flush_denormals`; the caller's
    settings come back when the block ends.

    :param device: the training device
    :param num_threads: see :func:`resolve_num_threads`
    :param flush_denormal: see :func:`flush_denormals`
    """
    with training_threads(device, num_threads), flush_denormals(flush_denormal):
        yield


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
