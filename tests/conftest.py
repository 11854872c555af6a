"""Shared test set-up."""

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import torch as th

os.environ.setdefault("MPLBACKEND", "Agg")

#: The paper's pipeline (zoo/paper/) and the benchmarks (zoo/benchmarks/) are folders of scripts that use the
#: installed zoo and are not installed themselves; their tests import them by name, as the scripts import each other.
SCRIPT_FOLDERS = tuple(Path(__file__).resolve().parents[1] / "zoo" / name for name in ("paper", "benchmarks"))
sys.path.extend(str(folder) for folder in SCRIPT_FOLDERS if str(folder) not in sys.path)


@pytest.fixture(autouse=True)
def one_torch_thread():
    """
    Tiny networks run fastest on one thread, and with two threads each they slow down many times over
    when the other pytest-xdist worker holds a core.
    """
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


#: The longest a test waits for a subprocess to reach a state (a file written, a trial started) or to exit.
#: Tests wait on states, never on a fixed time; this only turns a hang into a failure, well inside
#: pytest-timeout's limit per test.
SAFETY_TIMEOUT_S = 600


@pytest.fixture
def wait_until() -> Callable[..., None]:
    """
    ``wait_until(condition, process, what)``: poll ``condition()`` until it is true; fail at once, with the
    process's log, if ``process`` exits first (``log`` names the file its output goes to).
    """

    def wait(
        condition: Callable[[], bool],
        process: subprocess.Popen | None = None,
        what: str = "the condition",
        log: str | os.PathLike | None = None,
    ) -> None:
        deadline = time.monotonic() + SAFETY_TIMEOUT_S
        while not condition():
            if process is not None and process.poll() is not None:
                output = open(log).read()[-4000:] if log is not None else ""
                pytest.fail(f"the process exited ({process.returncode}) before {what}:\n{output}")
            if time.monotonic() > deadline:
                pytest.fail(f"no {what} after {SAFETY_TIMEOUT_S} s")
            time.sleep(0.1)

    return wait


def default_sigint() -> None:
    """
    ``preexec_fn`` of a subprocess that a test interrupts: a shell without job control starts background
    jobs (pytest among them) with SIGINT ignored, and the child would inherit that.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def processes_mentioning(text: str) -> list[int]:
    """The live processes whose command line contains ``text`` (Linux: from /proc)."""
    found = []
    for entry in os.listdir("/proc"):
        try:
            if entry.isdigit() and text in open(f"/proc/{entry}/cmdline").read():
                found.append(int(entry))
        except OSError:
            pass
    return found
