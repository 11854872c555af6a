"""How the zoo's scripts run from a command line: the ``--num-threads`` flag, the command line as it is recorded
(credentials redacted), where an ``-o`` file goes and how a written file is reported (``wrote``/``overwrote
<path>``), and stopping on Ctrl-C or SIGTERM with exit status 130. Free of torch at import time
(``compare.py`` imports it). rl_zoo3 has none of these (it records its arguments, a storage password included,
in ``args.yml``).
"""

from __future__ import annotations

import argparse
import re
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: The exit status of a script stopped by Ctrl-C or SIGTERM (a shell's 128 + SIGINT).
EXIT_INTERRUPTED = 128 + signal.SIGINT
#: ``train.py --eval-freq``'s default: environment steps between the evaluations during training (``compare.py``
#: trains with a snapshot at each of them for ``--select-checkpoint``).
DEFAULT_EVAL_FREQ = 10_000


def _raise_keyboard_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def stop_on_sigterm() -> None:
    """
    Make SIGTERM (``kill``, a batch scheduler's preemption, ``docker stop``) stop a script as Ctrl-C does.
    It is also the only way to stop a script started in the background by a non-interactive shell, which
    starts it with SIGINT ignored (POSIX). Call it from the main thread.
    """
    signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)


def add_num_threads_argument(parser: argparse.ArgumentParser) -> None:
    """``--num-threads``, default 1: see :func:`set_num_threads`."""
    parser.add_argument(
        "--num-threads",
        type=int,
        default=1,
        help="torch threads of this process (default 1: the zoo's small networks run fastest on "
        "one, and several slow down many times over when another process holds a core; "
        "0 or -1: torch's default)",
    )


def set_num_threads(num_threads: int) -> None:
    """
    Set torch's threads as a choice that the models' ``learn()`` keeps
    (:func:`sb3_pemaddpg.common.runtime.set_num_threads`; without one it trains on one thread).

    :param num_threads: torch threads (``<= 0``: torch's default, one per core)
    """
    import torch as th

    from sb3_pemaddpg.common import runtime

    runtime.set_num_threads(num_threads if num_threads > 0 else th.get_num_threads())


#: ``scheme://user:password@`` in a URL; the password runs to the last ``@`` before a space, so that one
#: with an unencoded ``@`` is hidden whole.
_URL_PASSWORD = re.compile(r"(?P<head>[A-Za-z][A-Za-z0-9+.\-]*://[^:/@\s]*):\S*@")


def redact_credentials(text: str) -> str:
    """
    ``text`` with the password of every URL in it replaced by ``***`` (``postgresql://u:***@host/db``),
    for anything that is recorded: reports, study attributes, ``config.yml``, logs, printed commands.
    """
    return _URL_PASSWORD.sub(r"\g<head>:***@", text)


#: Where an ``-o`` file name without a folder goes (``export.py``, ``export_policy.py``): ``<run>/export/``, or
#: ``<folder>/export/`` for ``export.py --model``.
EXPORT_DIR = "export"


def output_path(output: str | Path, base: Path, suffix: str) -> Path:
    """
    The file that an export's ``-o`` names: as given when it has a folder in it, else under ``base/export/``
    (never into the current folder).

    :param output: the ``-o`` value (``team.onnx``, ``logs/team.onnx``, ``./team.onnx``, an absolute path)
    :param base: the run folder, or the log folder (``-f``) for a model file
    :param suffix: the file's suffix (``.onnx``, ``.zip``), added when missing as the writers do
    :return: the file to write
    """
    path = Path(output)
    if path.name == str(output):  # a bare file name
        path = base / EXPORT_DIR / path
    return path if path.suffix == suffix else path.with_name(path.name + suffix)


def written_how(path: str | Path) -> str:
    """
    How a script reports a file it is about to write, on its own line as ``<how> <path>``: every file written is
    printed, and none is overwritten without saying so. Call it before writing.

    :param path: the file about to be written
    :return: ``"overwrote"`` when the file exists, else ``"wrote"``
    """
    return "overwrote" if Path(path).exists() else "wrote"


def command_line() -> str:
    """This process's command line as it is recorded, credentials redacted."""
    return redact_credentials(" ".join(getattr(sys, "orig_argv", sys.argv)))


def defer_interrupts() -> Callable[[], None]:
    """Ignore further Ctrl-C and SIGTERM (a second one must not cut the model's save short); returns the undo."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = {signum: signal.signal(signum, signal.SIG_IGN) for signum in (signal.SIGINT, signal.SIGTERM)}
    return lambda: [signal.signal(signum, handler) for signum, handler in previous.items()] and None
