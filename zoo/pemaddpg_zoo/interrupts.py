"""How the zoo's scripts stop: Ctrl-C and SIGTERM alike, exit status 130. Free of torch (compare.py imports it)."""

from __future__ import annotations

import signal
from typing import Any

#: The exit status of a script stopped by Ctrl-C or SIGTERM (a shell's 128 + SIGINT).
EXIT_INTERRUPTED = 128 + signal.SIGINT


def _raise_keyboard_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def stop_on_sigterm() -> None:
    """
    Make SIGTERM (``kill``, a batch scheduler's preemption, ``docker stop``) stop a script as Ctrl-C does.
    It is also the only way to stop a script started in the background by a non-interactive shell, which
    starts it with SIGINT ignored (POSIX). Call it from the main thread.
    """
    signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
