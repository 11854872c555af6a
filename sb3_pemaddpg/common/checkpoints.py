"""Checkpoints that let a long (PE-)MADDPG training survive a stop, and the resume that continues it."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import GymEnv

if TYPE_CHECKING:
    from sb3_pemaddpg.pemaddpg.pemaddpg import PEMADDPG

#: The files of one checkpoint folder.
MODEL_FILE, REPLAY_FILE, DEMONSTRATIONS_FILE, PROGRESS_FILE = (
    "model.zip",
    "replay_buffer.pkl",
    "demonstration_buffer.pkl",
    "progress.json",
)
_PREFIX = "checkpoint_"


class ResumableCheckpointCallback(BaseCallback):
    """
    At every multiple of ``save_freq`` env steps, write everything a training needs to continue: the model
    (networks, optimizers, noise sigma, step and episode counters, PER beta), the replay buffer with its
    sum-tree and max priority, the demonstration buffer of a warm start, and the total budget. Each checkpoint is
    written to a temporary folder and renamed into place (atomic on one file system), so a stop while
    writing leaves the previous checkpoints intact; the last ``keep`` are kept.

    :param save_freq: env steps between checkpoints (over all env copies)
    :param save_path: the folder of the ``checkpoint_<steps>`` folders
    :param keep: how many recent checkpoints to keep
    :param verbose: 1 prints each checkpoint
    """

    def __init__(self, save_freq: int, save_path: str | Path, keep: int = 2, verbose: int = 0):
        super().__init__(verbose)
        if save_freq < 1:
            raise ValueError(f"save_freq must be >= 1, got {save_freq}.")
        if keep < 1:
            raise ValueError(f"keep must be >= 1, got {keep}.")
        self.save_freq, self.save_path, self.keep = save_freq, Path(save_path), keep
        self._last_saved = 0

    def _on_training_start(self) -> None:
        self._last_saved = self.num_timesteps

    def _on_step(self) -> bool:
        # At each multiple of save_freq, so that a run resumed from a stop between two checkpoints (the one a
        # Ctrl-C writes) goes on checkpointing where the uninterrupted run would have.
        if self.num_timesteps // self.save_freq > self._last_saved // self.save_freq:
            self._last_saved = self.num_timesteps
            path = save_checkpoint(self.model, self.save_path, self.keep)
            if self.verbose:
                print(f"Checkpoint at {self.num_timesteps} steps: {path}")
        return True


def save_checkpoint(model: Any, save_path: str | Path, keep: int = 2) -> Path:
    """
    Write one checkpoint of ``model`` atomically and delete all but the ``keep`` most recent.

    :param model: a PEMADDPG or MADDPG model inside ``learn()``
    :param save_path: the folder of the checkpoints
    :param keep: how many checkpoints to keep
    :return: the new checkpoint's folder
    """
    save_path = Path(save_path)
    save_path.mkdir(parents=True, exist_ok=True)
    final = save_path / f"{_PREFIX}{model.num_timesteps}"
    partial = save_path / f".partial_{_PREFIX}{model.num_timesteps}"
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir()
    model.save(partial / MODEL_FILE)
    model.save_replay_buffer(partial / REPLAY_FILE)
    if getattr(model, "demonstration_buffer", None) is not None:
        model.save_demonstration_buffer(partial / DEMONSTRATIONS_FILE)
    progress = {"num_timesteps": model.num_timesteps, "total_timesteps": model._total_timesteps}
    (partial / PROGRESS_FILE).write_text(json.dumps(progress))
    shutil.rmtree(final, ignore_errors=True)
    os.replace(partial, final)
    for old in list_checkpoints(save_path)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def list_checkpoints(save_path: str | Path) -> list[Path]:
    """
    :param save_path: the folder of the checkpoints
    :return: its complete checkpoints, oldest first
    """
    folders = [p for p in Path(save_path).glob(f"{_PREFIX}*") if (p / PROGRESS_FILE).exists()]
    return sorted(folders, key=lambda p: int(p.name[len(_PREFIX) :]))


def load_checkpoint(
    algo_class: type[PEMADDPG], checkpoint: str | Path, env: GymEnv, **load_kwargs: Any
) -> tuple[PEMADDPG, int]:
    """
    Load a checkpoint written by :class:`ResumableCheckpointCallback` (unpickling trusts the files).

    :param algo_class: ``PEMADDPG`` or ``MADDPG``
    :param checkpoint: a checkpoint folder, or the folder of checkpoints (then its latest is taken)
    :param env: the env to continue in
    :param load_kwargs: passed to ``algo_class.load`` (e.g. ``device``)
    :return: the model, with its buffers, and the steps left of its budget. Continue with
        ``model.learn(steps_left, reset_num_timesteps=False)``: SB3 then adds the steps done to the budget,
        so the learning-rate schedules and PER's beta go on from where they were. Resume is statistically,
        not bitwise, equivalent: the interrupted episode restarts from a reset and the random streams
        differ.
    """
    checkpoint = Path(checkpoint)
    if not (checkpoint / PROGRESS_FILE).exists():
        found = list_checkpoints(checkpoint)
        if not found:
            raise FileNotFoundError(f"No complete checkpoint in {checkpoint}.")
        checkpoint = found[-1]
    progress = json.loads((checkpoint / PROGRESS_FILE).read_text())
    model = algo_class.load(checkpoint / MODEL_FILE, env=env, **load_kwargs)
    model.load_replay_buffer(checkpoint / REPLAY_FILE)
    if (checkpoint / DEMONSTRATIONS_FILE).exists():
        model.load_demonstration_buffer(checkpoint / DEMONSTRATIONS_FILE)
    return model, int(progress["total_timesteps"]) - model.num_timesteps
