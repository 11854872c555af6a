"""Where an Optuna study lives: an RDB storage with a heartbeat, from ``--storage`` or the environment.

``sqlite:///<log folder>/study.db`` by default, or any SQLAlchemy URL (PostgreSQL for many machines) from
``--storage`` or, to keep a password out of the command line, the environment variable
``SB3_PEMADDPG_STORAGE`` (:data:`STORAGE_ENV`). Always an ``RDBStorage`` with a heartbeat, so that a worker
killed mid-trial leaves a trial that the next worker to start a trial marks FAIL and re-queues
(``RetryHeartbeatStaleTrialCallback``); workers started together retry the creation of the tables.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings
from dataclasses import dataclass
from typing import Any

import optuna
import sqlalchemy.exc
from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback

from pemaddpg_zoo.commandline import redact_credentials

#: The environment variable that gives the storage URL when ``--storage`` does not: a password in it stays
#: out of the command line (``ps``, shell history) and out of every recorded command.
STORAGE_ENV = "SB3_PEMADDPG_STORAGE"


STORAGE_HELP = (
    f"database URL shared by all workers, e.g. postgresql+psycopg2://user:password@host/db; better "
    f"in the environment variable {STORAGE_ENV}, which keeps the password out of the command line "
    "(default: sqlite:///<log folder>/study.db)"
)


def default_storage_url(log_folder: str) -> str:
    """The SQLite file a study lives in when no ``--storage`` is given."""
    return f"sqlite:///{os.path.abspath(os.path.join(log_folder, 'study.db'))}"


def storage_url(url: str | None, log_folder: str) -> str:
    """
    :param url: ``--storage`` (``None``: not given)
    :param log_folder: where the default SQLite file goes
    :return: ``url``, else ``$SB3_PEMADDPG_STORAGE``, else the default SQLite file
    """
    return url or os.environ.get(STORAGE_ENV) or default_storage_url(log_folder)


def make_storage(
    url: str | None,
    log_folder: str,
    heartbeat_interval: int = 60,
    grace_period: int | None = None,
    max_retry: int | None = 3,
) -> RDBStorage:
    """
    An RDB storage with a heartbeat: a trial whose worker stops beating for ``grace_period`` seconds is
    marked FAIL by the next worker that starts a trial, and re-queued up to ``max_retry`` times.

    :param url: a SQLAlchemy URL (``sqlite:///...``, ``postgresql+psycopg2://user@host/db``); ``None``:
        ``$SB3_PEMADDPG_STORAGE``, else ``sqlite:///<log_folder>/study.db``
    :param log_folder: where the default SQLite file goes
    :param heartbeat_interval: seconds between a running trial's heartbeats
    :param grace_period: seconds without a heartbeat before a trial is stale (``None``: twice the interval)
    :param max_retry: how many times a stale trial is re-queued (``None``: always)
    :return: the storage
    """
    if heartbeat_interval < 1:
        raise ValueError(f"--heartbeat-interval must be >= 1 second, got {heartbeat_interval}.")
    if grace_period is not None and grace_period <= heartbeat_interval:
        raise ValueError(
            f"--heartbeat-grace-period ({grace_period} s) must exceed --heartbeat-interval ({heartbeat_interval} s), "
            "or every live trial would look stale."
        )
    url = storage_url(url, log_folder)
    if url == default_storage_url(log_folder):
        os.makedirs(log_folder, exist_ok=True)
    elif "://" not in url:
        raise ValueError(
            f"--storage (or ${STORAGE_ENV}) {redact_credentials(url)!r} is not a database URL. Pass e.g. "
            "sqlite:///path/study.db or "
            "postgresql+psycopg2://user:password@host:5432/db (journal files are not supported: in Optuna 5 only "
            "RDB storages have the heartbeat that recovers the trials of killed workers)."
        )
    engine_kwargs: dict[str, Any] = {}
    if url.startswith("sqlite"):
        # Several processes on one SQLite file wait for its lock instead of failing at once.
        engine_kwargs["connect_args"] = {"timeout": 60}
    else:
        # Servers drop idle connections (a trial can train for hours between two queries).
        engine_kwargs["pool_pre_ping"] = True
    for attempt in range(5):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                return RDBStorage(
                    url,
                    engine_kwargs=engine_kwargs,
                    heartbeat_interval=heartbeat_interval,
                    grace_period=grace_period,
                    heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(max_retry=max_retry),
                )
        except (sqlalchemy.exc.IntegrityError, sqlalchemy.exc.OperationalError, sqlalchemy.exc.ProgrammingError):
            # Workers started together on a new database race to create Optuna's tables ("already exists",
            # duplicate version row); the loser finds them made on its next try.
            if attempt == 4:
                raise
            time.sleep(0.5 + attempt)
    raise AssertionError("unreachable")


@dataclass(frozen=True)
class StorageSettings:
    """
    Where a study lives, and its workers' heartbeats (:func:`make_storage`).

    :param url: a SQLAlchemy URL (``None``: ``$SB3_PEMADDPG_STORAGE``, else the log folder's SQLite file)
    :param heartbeat_interval: seconds between a running trial's heartbeats
    :param grace_period: seconds without a heartbeat before a trial is stale (``None``: twice the interval)
    :param max_retry: how many times a stale trial is re-queued (``None``: always)
    """

    url: str | None = None
    heartbeat_interval: int = 60
    grace_period: int | None = None
    max_retry: int | None = 3

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> StorageSettings:
        """The settings of :func:`add_storage_arguments`' flags."""
        return cls(args.storage, args.heartbeat_interval, args.heartbeat_grace_period, args.failed_trial_max_retry)

    def make(self, log_folder: str) -> RDBStorage:
        """The storage, with the default SQLite file in ``log_folder``."""
        return make_storage(self.url, log_folder, self.heartbeat_interval, self.grace_period, self.max_retry)


def add_storage_arguments(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--storage`` and the heartbeat flags of :func:`make_storage` (``train.py -optimize``, ``sensitivity.py``)."""
    parser.add_argument("--storage", type=str, default=None, help=STORAGE_HELP)
    parser.add_argument(
        "--heartbeat-interval", type=int, default=60, help="Seconds between a running trial's heartbeats"
    )
    parser.add_argument(
        "--heartbeat-grace-period",
        type=int,
        default=None,
        help="Seconds without heartbeat after which a trial of a dead worker is FAIL and re-queued "
        "(default: twice the interval)",
    )
    parser.add_argument("--failed-trial-max-retry", type=int, default=3, help="Re-queues of a stale trial")
