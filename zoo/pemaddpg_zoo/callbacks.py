"""The callbacks that write a training run's per-episode (``episodes.csv``) and per-evaluation
(``eval_metrics.csv``) metrics, its model snapshots named in environment steps, and its progress bar.
"""

from __future__ import annotations

import csv
import os
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback, ProgressBarCallback
from stable_baselines3.common.vec_env import VecEnv

from pemaddpg_zoo.episodes import EPISODE_COLUMNS, EVAL_METRICS_COLUMNS, METRIC_KEYS, summarize_episodes
from pemaddpg_zoo.runs import VALIDATION_SEED


class CsvWriter:
    """Appends rows to a CSV file, flushed after each row so an interrupted run keeps them.

    A file started by an older version with other columns keeps its own header (a resumed run's rows stay
    aligned with it); the columns it lacks are named in a warning, since they are not written.
    """

    def __init__(self, path: str | Path, columns: Sequence[str]):
        self.path = Path(path)
        new = not self.path.exists() or self.path.stat().st_size == 0
        if not new:
            with open(self.path, newline="") as existing:
                header = next(csv.reader(existing), [])
            missing = [c for c in columns if c not in header]
            if missing:
                msg = f"{self.path} was started without the columns {missing}: they are not written to it"
                warnings.warn(msg, stacklevel=2)
            columns = header
        self._file = open(self.path, "a", newline="")  # kept open for the whole run
        self._writer = csv.DictWriter(self._file, fieldnames=list(columns), extrasaction="ignore")
        if new:
            self._writer.writeheader()
            self._file.flush()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class EpisodeLogCallback(BaseCallback):
    """
    Writes ``episodes.csv``: one row per finished training episode of the team (for agents-as-envs
    VecEnvs, the agents of one env copy finish together and make one row).

    :param path: the CSV file (appended to, so a resumed run may start from copied rows)
    :param agents_per_step: SB3 timesteps per env step (``n_agents`` for agents-as-envs, else 1)
    :param first_episode: number of the first episode written (continues a resumed run's count)
    :param wall_time_offset: seconds already trained before this run (a resumed run's)
    """

    def __init__(
        self, path: str | Path, agents_per_step: int = 1, first_episode: int = 0, wall_time_offset: float = 0.0
    ):
        super().__init__()
        self.path = path
        self.agents_per_step = agents_per_step
        self.n_episodes = first_episode
        self.wall_time_offset = wall_time_offset
        self._writer: CsvWriter | None = None
        self._start = time.perf_counter()

    def _on_training_start(self) -> None:
        self._writer = CsvWriter(self.path, EPISODE_COLUMNS)
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        assert self._writer is not None
        infos, dones = self.locals["infos"], self.locals["dones"]
        n = self.agents_per_step
        for first in range(0, len(dones), n):
            if not dones[first]:
                continue
            team = infos[first : first + n]
            metrics = team[0].get("episode_metrics", {})
            row = {
                "episode": self.n_episodes,
                "timesteps": self.num_timesteps // n,
                # Monitor's team return is already the mean over agents; VecMonitor's are per agent.
                "team_reward": float(np.mean([info["episode"]["r"] for info in team])),
                "is_success": int(bool(team[0].get("is_success", False))),
                "end_cause": metrics.get("end_cause", ""),
                "end_detail": metrics.get("end_detail", ""),
                "end_agents": metrics.get("end_agents", ""),
                "wall_time_s": round(self.wall_time_offset + time.perf_counter() - self._start, 3),
            }
            row.update({key: metrics.get(key, "") for key in METRIC_KEYS})
            self._writer.write(row)
            self.n_episodes += 1
        return True

    def _on_training_end(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


class MetricsEvalCallback(EvalCallback):
    """
    SB3's ``EvalCallback`` (``evaluations.npz``, ``best_model.zip``) that also writes the metrics and end
    counts of each evaluation to ``eval_metrics.csv`` and reseeds the eval env before each evaluation, so
    that all evaluations play the same episodes. With one env copy per episode (``train.py``'s default),
    each copy plays exactly one episode, so episode ``i`` is seed ``VALIDATION_SEED + i``
    (:func:`validation_seeds`), as the final evaluation plays one episode per seed.

    :param eval_env: the eval VecEnv (from :func:`make_vec_env_for`)
    :param seed: seed of the eval env's first copy at every evaluation (:data:`VALIDATION_SEED`)
    :param agents_per_step: ``n_agents`` for agents-as-envs VecEnvs (their sub-envs are agents), else 1
    :param n_eval_episodes: team episodes per evaluation
    :param kwargs: the other arguments of ``EvalCallback`` (``eval_freq`` counts env steps per env copy)
    """

    def __init__(
        self,
        eval_env: VecEnv,
        seed: int = VALIDATION_SEED,
        agents_per_step: int = 1,
        n_eval_episodes: int = 10,
        **kwargs: Any,
    ):
        # Every agent sub-env counts its own episodes: n_agents of them per team episode.
        super().__init__(eval_env, n_eval_episodes=n_eval_episodes * agents_per_step, **kwargs)
        self.seed = seed
        self.agents_per_step = agents_per_step
        self.episode_metrics: list[dict[str, Any]] = []
        self.last_aggregate: dict[str, float] | None = None
        self._writer: CsvWriter | None = None

    def _init_callback(self) -> None:
        super()._init_callback()
        if self.log_path is not None:
            self._writer = CsvWriter(
                os.path.join(os.path.dirname(self.log_path), "eval_metrics.csv"), EVAL_METRICS_COLUMNS
            )

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        info = locals_["info"]
        if locals_["done"] and locals_["i"] % self.agents_per_step == 0 and "episode_metrics" in info:
            self.episode_metrics.append(info["episode_metrics"])

    def _on_step(self) -> bool:
        evaluating = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        if evaluating:
            self.eval_env.seed(self.seed)
            self.episode_metrics = []
        continue_training = super()._on_step()
        if evaluating:
            if self.agents_per_step > 1 and self.log_path is not None:
                # evaluations.npz in environment steps, as every other file of the run.
                self.evaluations_timesteps[-1] = self.num_timesteps // self.agents_per_step
                successes = dict(successes=self.evaluations_successes) if self.evaluations_successes else {}
                np.savez(
                    self.log_path,
                    timesteps=self.evaluations_timesteps,
                    results=self.evaluations_results,
                    ep_lengths=self.evaluations_length,
                    **successes,
                )

            # SB3 keeps the per-episode rewards only with a log path; without one the std is unknown.
            std_reward = float(np.std(self.evaluations_results[-1])) if self.evaluations_results else float("nan")
            agg: dict[str, float] = {
                "timesteps": self.num_timesteps // self.agents_per_step,
                "mean_reward": float(self.last_mean_reward),
                "std_reward": std_reward,
            }
            if self.episode_metrics:
                agg.update(summarize_episodes(self.episode_metrics))
            self.last_aggregate = agg
            if self._writer is not None:
                self._writer.write(agg)
        return continue_training

    def restore(self, up_to_timesteps: int) -> None:
        """
        Continue a resumed run's evaluations: ``evaluations.npz`` (read back, cut to the checkpoint) goes on
        growing, and ``best_model.zip`` is replaced only by a model better than the best before.

        :param up_to_timesteps: the checkpoint's environment steps (later evaluations are dropped)
        """
        if self.log_path is None or not os.path.isfile(self.log_path + ".npz"):
            return
        with np.load(self.log_path + ".npz") as saved:
            keep = saved["timesteps"] <= up_to_timesteps
            self.evaluations_timesteps = saved["timesteps"][keep].tolist()
            self.evaluations_results = saved["results"][keep].tolist()
            self.evaluations_length = saved["ep_lengths"][keep].tolist()
            if "successes" in saved:
                self.evaluations_successes = saved["successes"][keep].tolist()
        if self.evaluations_results:
            self.best_mean_reward = float(max(np.mean(results) for results in self.evaluations_results))

    def _on_training_end(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


class SnapshotCallback(CheckpointCallback):
    """
    SB3's ``CheckpointCallback`` (``rl_model_<steps>_steps.zip``, all kept) with ``<steps>`` in environment steps,
    as every other step count of a run: SB3 names the snapshot by its own counter, which for agents-as-envs
    VecEnvs counts ``n_agents`` agent transitions per environment step.

    :param save_freq: snapshot every this many calls (environment steps per env copy)
    :param save_path: the run folder
    :param agents_per_step: SB3 timesteps per environment step (``n_agents`` for agents-as-envs, else 1)
    :param kwargs: the other arguments of ``CheckpointCallback``
    """

    def __init__(self, save_freq: int, save_path: str, agents_per_step: int = 1, **kwargs: Any):
        super().__init__(save_freq, save_path, **kwargs)
        self.agents_per_step = agents_per_step

    def _checkpoint_path(self, checkpoint_type: str = "", extension: str = "") -> str:
        steps = self.num_timesteps // self.agents_per_step
        return os.path.join(self.save_path, f"{self.name_prefix}_{checkpoint_type}{steps}_steps.{extension}")


class RunProgressBarCallback(ProgressBarCallback):
    """
    SB3's progress bar over the run's whole budget in environment steps: a resumed run's bar starts at its
    checkpoint's step. SB3's counts this ``learn()`` call's steps from 0 (a resumed run's shows the steps left,
    not where the run is) and, for agents-as-envs VecEnvs, counts agent transitions.

    :param agents_per_step: SB3 timesteps per environment step (``n_agents`` for agents-as-envs, else 1)
    """

    def __init__(self, agents_per_step: int = 1):
        super().__init__()
        self.agents_per_step = agents_per_step

    def _on_training_start(self) -> None:
        from tqdm.rich import tqdm  # SB3's bar (ProgressBarCallback's __init__ checked that it imports)

        # ``total_timesteps`` of learn() has the steps done added when the step counter continues.
        n = self.agents_per_step
        self.pbar = tqdm(total=self.locals["total_timesteps"] // n, initial=self.model.num_timesteps // n)

    def _on_step(self) -> bool:
        self.pbar.update(self.training_env.num_envs // self.agents_per_step)
        return True
