"""The subprocesses of ``compare.py``'s grid: each run in its own process group, stopped with one SIGTERM on an
interrupt. Free of torch. rl_zoo3 runs one experiment per process and has nothing to stop a set of them.
"""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import threading
from collections.abc import Sequence
from pathlib import Path

from pemaddpg_zoo.commandline import EXIT_INTERRUPTED


class Processes:
    """The grid's live subprocesses, so that an interrupt can stop them and no new one starts after it.

    Each run gets its own process group: a terminal's Ctrl-C then reaches this process only, which
    forwards exactly one SIGTERM to every run (a second signal could cut a model's save short). SIGTERM,
    not SIGINT: runs of a compare.py started in the background by a shell inherit SIGINT ignored, and
    train.py stops on SIGTERM exactly as on Ctrl-C.

    :param cwd: the folder the commands run in
    """

    def __init__(self, cwd: Path) -> None:
        self.cwd = cwd
        self._lock = threading.Lock()
        self._live: set[subprocess.Popen] = set()
        self.stopping = False

    def run(self, cmd: Sequence[str], log: Path, timeout: float | None = None) -> int:
        """Run ``cmd`` in :attr:`cwd` with one BLAS/OpenMP thread, its output to ``log``.

        :return: the exit status (-9 when it ran past ``timeout``; 130 when interrupted or never started
            because the grid was interrupted).
        """
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
        log.parent.mkdir(parents=True, exist_ok=True)
        with open(log, "a") as f:
            with self._lock:
                if self.stopping:
                    return EXIT_INTERRUPTED
                f.write(f"$ {shlex.join(cmd)}\n")  # no credentials: the runs use no database
                f.flush()
                process = subprocess.Popen(
                    cmd, stdout=f, stderr=subprocess.STDOUT, cwd=self.cwd, env=env, process_group=0
                )
                self._live.add(process)
            try:
                return process.wait(timeout)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
                f.write(f"\n*** killed after {timeout} s\n")
                return -9
            finally:
                with self._lock:
                    self._live.discard(process)

    def interrupt(self) -> int:
        """Start no more runs and send SIGTERM to the live ones; returns how many were live."""
        with self._lock:
            self.stopping = True
            for process in self._live:
                process.send_signal(signal.SIGTERM)
            return len(self._live)
