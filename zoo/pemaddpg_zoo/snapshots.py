"""A run's model snapshots (``rl_model_<steps>_steps.zip`` of ``train.py --save-freq``) and the choice of one on
the evaluations during training (``--select-checkpoint``). Free of torch (``compare.py`` imports it). rl_zoo3
loads a snapshot by its steps (``--load-checkpoint``) or the best model on mean reward (``--load-best``); it does
not rank snapshots on validation metrics.
"""

from __future__ import annotations

import csv
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np


def snapshot_steps(run_dir: str | Path) -> list[int]:
    """
    :param run_dir: the run folder
    :return: the environment steps of its model snapshots (``rl_model_<steps>_steps.zip``), ascending
    """
    return sorted(int(p.name.split("_")[2]) for p in Path(run_dir).glob("rl_model_*_steps.zip"))


#: A snapshot's files, as SB3's ``CheckpointCallback`` names them: ``rl_model_<steps>_steps.zip`` and, with
#: ``--save-replay-buffer`` or a ``VecNormalize``, ``rl_model_replay_buffer_<steps>_steps.pkl`` and
#: ``rl_model_vecnormalize_<steps>_steps.pkl``.
_SNAPSHOT_FILE = re.compile(r"rl_model_(?:[a-z_]+_)?(\d+)_steps\.\w+")


def snapshot_files_after(run_dir: str | Path, steps: int) -> list[Path]:
    """
    :param run_dir: the run folder
    :param steps: environment steps
    :return: the files of its model snapshots after ``steps`` (those of a branch that a resume at ``steps``
        abandons)
    """
    found = [(_SNAPSHOT_FILE.fullmatch(p.name), p) for p in Path(run_dir).glob("rl_model_*_steps.*")]
    return sorted(p for match, p in found if match is not None and int(match.group(1)) > steps)


#: The validation metrics ``--select-checkpoint`` ranks a run's snapshots on (``eval_metrics.csv`` columns;
#: higher is better for each).
SELECTION_METRICS = ("MCR", "OAR", "FKR", "mean_reward")


@dataclass(frozen=True)
class SelectedCheckpoint:
    """
    The snapshot of a run at its best validation point on one metric (:func:`select_checkpoint`).

    :param steps: its environment steps
    :param metric: the metric it was selected on
    :param value: the metric's validation value at those steps
    :param mean_reward: the validation mean reward at those steps (the tie-break)
    :param n_candidates: the evaluations that had a snapshot and were ranked
    """

    steps: int
    metric: str
    value: float
    mean_reward: float
    n_candidates: int

    def describe(self) -> str:
        return (
            f"the snapshot at {self.steps} steps: the best validation {self.metric} ({self.value:g}, mean reward "
            f"{self.mean_reward:.2f}) of the {self.n_candidates} evaluations with a snapshot"
        )


def selection_record(selected: SelectedCheckpoint | None) -> dict[str, Any] | None:
    """How a model was selected, for the JSON records of evaluations and exports (None: not selected)."""
    return None if selected is None else asdict(selected)


def select_checkpoint(run_dir: str | Path, metric: str) -> SelectedCheckpoint:
    """
    The run's snapshot at the evaluation during training (``eval_metrics.csv``, validation seeds disjoint from
    the evaluation seeds) with the highest ``metric``; ties go to the higher mean reward, then to the later
    snapshot. Only evaluations with a snapshot at their steps are ranked (``train.py --save-freq`` equal to
    ``--eval-freq`` keeps one at each). SB3's ``best_model.zip`` is selected on mean reward alone, which can
    prefer a model that completes fewer missions.

    :param run_dir: the run folder
    :param metric: one of :data:`SELECTION_METRICS`
    :return: the selected snapshot
    """
    if metric not in SELECTION_METRICS:
        raise ValueError(f"Unknown selection metric {metric!r}: use one of {list(SELECTION_METRICS)}.")
    path = Path(run_dir) / "eval_metrics.csv"
    if not path.is_file():
        raise FileNotFoundError(f"No {path}: the run did not evaluate during training (train with --eval-freq > 0).")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    snapshots = set(snapshot_steps(run_dir))
    ranked = []
    for row in rows:
        steps, value = int(float(row["timesteps"])), float(row[metric] or "nan")
        if steps in snapshots:
            # A metric without a value (FKR of an evaluation without flight) ranks below every value.
            ranked.append((-np.inf if np.isnan(value) else value, float(row["mean_reward"]), steps, value))
    if not ranked:
        evaluated = [int(float(row["timesteps"])) for row in rows]
        raise FileNotFoundError(
            f"None of the evaluations of {run_dir} (at steps {evaluated}) has a model snapshot (snapshots: "
            f"{sorted(snapshots) or 'none'}): train with --save-freq equal to --eval-freq."
        )
    _, mean_reward, steps, value = max(ranked)
    return SelectedCheckpoint(steps, metric, value, mean_reward, len(ranked))


def set_aside_abandoned_branch(run_dir: Path, checkpoint_dir: str, steps: int) -> None:
    """
    A run resumed at ``steps`` abandons what its first segment wrote after them: its newer checkpoints and model
    snapshots go to ``<checkpoint_dir>/abandoned_at_<steps>/`` (never deleted), and the move is said.

    :param run_dir: the run folder
    :param checkpoint_dir: the name of its checkpoints' folder
    :param steps: the environment steps of the checkpoint resumed from
    """
    from sb3_pemaddpg.common.checkpoints import set_aside_newer_checkpoints

    later_snapshots = snapshot_files_after(run_dir, steps)
    moved = set_aside_newer_checkpoints(run_dir / checkpoint_dir, steps, also=later_snapshots)
    if moved is not None:
        print(
            f"Resuming at step {steps}: the abandoned branch's later checkpoints and snapshots moved to {moved}: "
            f"{', '.join(sorted(p.name for p in moved.iterdir()))}",
            flush=True,
        )


def remove_finished_checkpoints(checkpoint_dir: Path, verbose: int = 0) -> None:
    """
    Remove the resumable checkpoints of a run that finished its budget (``train.py`` without
    ``--keep-checkpoints``); abandoned branches stay.

    :param checkpoint_dir: the run's checkpoints folder
    :param verbose: 1 says what was removed
    """
    from sb3_pemaddpg.common.checkpoints import remove_checkpoints

    removed = remove_checkpoints(checkpoint_dir)
    if removed and verbose > 0:
        names = ", ".join(p.name for p in removed)
        print(f"Removed the checkpoints of the finished run ({names}; keep them with --keep-checkpoints)")
