"""One Optuna trial of the zoo: build the model, train with seeded evaluations of the paper's metrics, report
them to the pruner, return the last one. A trial that raises, or whose metric is NaN or infinite, is FAIL,
never pruned; the value is the mean reward or the mission completion rate.
"""

from __future__ import annotations

import json
import math
import os
import socket
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import optuna
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from pemaddpg_zoo import hyperparams_opt, runs
from pemaddpg_zoo.callbacks import MetricsEvalCallback

METRICS = ("reward", "mcr")


#: Below this many evaluation episodes a success rate moves in steps too coarse to rank trials by.
MIN_MCR_EPISODES = 20


#: ``trial -> (hyperparams, seed)``: what a trial trains (sampled, or a grid point).
TrialSetup = Callable[[optuna.Trial], "tuple[dict[str, Any], int | None]"]


@dataclass
class TrialModel:
    """
    What a trial trains and evaluates.

    :param model: the model, built on its training env
    :param eval_env: the evaluation env
    :param agents_per_step: SB3 timesteps per environment step (``n_agents`` for agents-as-envs VecEnvs)
    """

    model: BaseAlgorithm
    eval_env: VecEnv
    agents_per_step: int = 1


#: ``(hyperparams, seed) -> TrialModel``: builds one trial's model and evaluation env.
ModelBuilder = Callable[[dict[str, Any], "int | None"], TrialModel]


class TrialEvalCallback(MetricsEvalCallback):
    """
    The zoo's evaluation (seeded episodes, six metrics) that reports the metric to the trial every
    ``eval_freq`` calls and stops training when the pruner says so (rl_zoo3's callback of the same name,
    with a choice of metric). A metric that is not finite raises, so the trial is FAIL, not pruned.

    :param eval_env: the evaluation env
    :param trial: the Optuna trial
    :param metric: ``"reward"`` (mean episode reward) or ``"mcr"`` (mission completion rate in %: the
        share of evaluation episodes whose last info says ``is_success``)
    :param n_evaluations: the trial's number of evaluations: the last one is never pruned (the trial has
        done all its work then; pruning it would only throw its result away). ``None``: any may be pruned
    :param kwargs: the arguments of :class:`callbacks.MetricsEvalCallback`
    """

    def __init__(
        self,
        eval_env: VecEnv,
        trial: optuna.Trial,
        metric: str = "reward",
        n_evaluations: int | None = None,
        **kwargs: Any,
    ):
        if metric not in METRICS:
            raise ValueError(f"Unknown metric {metric!r}; choose from {', '.join(METRICS)}.")
        super().__init__(eval_env, **kwargs)
        self.trial, self.metric, self.n_evaluations = trial, metric, n_evaluations
        self.eval_idx = 0
        self.last_value = float("nan")
        self.is_pruned = False

    def _metric_value(self) -> float:
        if self.metric == "reward":
            return float(self.last_mean_reward)
        if not self._is_success_buffer:
            raise ValueError("The metric mcr needs the env to report `is_success` in the last info of each episode.")
        return 100.0 * float(np.mean(self._is_success_buffer))

    def _on_step(self) -> bool:
        if self.eval_freq <= 0 or self.n_calls % self.eval_freq != 0:
            return True
        super()._on_step()
        value = self._metric_value()
        if not math.isfinite(value):
            raise FloatingPointError(
                f"Trial {self.trial.number}: the evaluation {self.metric} is {value} after {self.num_timesteps} steps."
            )
        self.eval_idx += 1
        self.last_value = value
        self.trial.report(value, self.eval_idx)
        last = self.n_evaluations is not None and self.eval_idx >= self.n_evaluations
        if not last and self.trial.should_prune():
            self.is_pruned = True
            return False
        return True


@dataclass
class Objective:
    """
    One trial: set it up (sample or grid point), build the model, train with evaluations, return the last
    evaluation's metric.

    :param setup: ``trial -> (hyperparams, seed)``
    :param build: ``(hyperparams, seed) -> TrialModel``
    :param n_timesteps: environment steps per trial
    :param n_evaluations: evaluations per trial (the pruner's steps)
    :param n_eval_episodes: episodes per evaluation
    :param metric: ``"reward"`` or ``"mcr"``
    :param optimization_log_path: per-trial folders ``trial_<n>`` with evaluations and best model
    :param verbose: print each trial's hyperparameters
    :param worker: this worker's name in the trials' user attributes (host:pid)
    """

    setup: TrialSetup
    build: ModelBuilder
    n_timesteps: int
    n_evaluations: int = 2
    n_eval_episodes: int = 5
    metric: str = "reward"
    optimization_log_path: str | None = None
    verbose: int = 1
    worker: str = field(default_factory=lambda: f"{socket.gethostname()}:{os.getpid()}")

    def __call__(self, trial: optuna.Trial) -> float:
        trial.set_user_attr("worker", self.worker)
        hyperparams, seed = self.setup(trial)
        trial.set_user_attr("seed", seed)
        trial.set_user_attr("hyperparams", runs.plain_data(hyperparams))
        if self.verbose:
            print(f"Trial {trial.number} ({self.worker}): {json.dumps(runs.plain_data(hyperparams))}", flush=True)
        built = self.build(hyperparams, seed)
        model, per_step = built.model, built.agents_per_step
        keep = self.optimization_log_path is not None
        # MetricsEvalCallback keeps its results only with a log path: a scratch folder when none is asked for.
        scratch = None if keep else tempfile.TemporaryDirectory(prefix="optuna_trial_")
        path = os.path.join(self.optimization_log_path, f"trial_{trial.number}") if keep else scratch.name  # type: ignore[union-attr,arg-type]
        n_copies = max(model.get_env().num_envs // per_step, 1)  # type: ignore[union-attr]
        # rl-zoo's spacing: n_evaluations evaluations over the trial, in calls of the vectorized env.
        eval_freq = max(self.n_timesteps // (self.n_evaluations * n_copies), 1)
        callback = TrialEvalCallback(
            built.eval_env,
            trial,
            self.metric,
            self.n_evaluations,
            agents_per_step=per_step,
            n_eval_episodes=self.n_eval_episodes,
            eval_freq=eval_freq,
            log_path=os.path.join(path, "evaluations"),
            best_model_save_path=path if keep else None,
            deterministic=True,
            verbose=1 if self.verbose >= 2 else 0,
        )
        start = time.perf_counter()
        try:
            model.learn(self.n_timesteps * per_step, callback=callback)
        finally:
            callback.on_training_end()  # closes eval_metrics.csv also when training raised
            model.get_env().close()  # type: ignore[union-attr]
            built.eval_env.close()
            if scratch is not None:
                scratch.cleanup()
        trial.set_user_attr("wall_s", round(time.perf_counter() - start, 2))
        if callback.is_pruned:
            raise optuna.TrialPruned()
        if callback.eval_idx == 0:
            raise RuntimeError(
                f"Trial {trial.number} ended after {model.num_timesteps // per_step} steps without an evaluation "
                f"(one every {eval_freq} calls): raise n_timesteps or lower --n-evaluations."
            )
        return callback.last_value


def sampled_setup(
    algo: str, base: dict[str, Any], seed: int | None = None, grid: dict[str, Sequence[Any]] | None = None
) -> TrialSetup:
    """
    Trials of a search: the algo's search space (or a ``grid`` of overrides) laid over ``base``. With a
    ``seed``, trial ``n`` trains with seed ``seed + n``; without one, unseeded (as rl-zoo).

    :param algo: the algo
    :param base: its resolved hyperparameters (YAML entry with ``policy_kwargs`` as a dict)
    :param seed: the base seed
    :param grid: the grid sampler's search space (then the algo's space is not used)
    :return: the setup function
    """
    sampler = hyperparams_opt.get_sampler(algo)

    def setup(trial: optuna.Trial) -> tuple[dict[str, Any], int | None]:
        if grid:
            overrides = {key: trial.suggest_categorical(key, list(values)) for key, values in grid.items()}
            hyperparams = hyperparams_opt.apply_overrides(base, overrides)
        else:
            hyperparams = hyperparams_opt.merge_hyperparams(base, sampler(trial))
        return hyperparams, None if seed is None else seed + trial.number

    return setup


def check_metric(metric: str, pruner: str, n_eval_episodes: int) -> None:
    """
    A success rate over a handful of episodes takes few values (0, 20, 40 % ...), so the median rule would
    prune on noise: refuse pruning on MCR below :data:`MIN_MCR_EPISODES` episodes, warn without pruning.
    """
    if metric != "mcr" or n_eval_episodes >= MIN_MCR_EPISODES:
        return
    message = (
        f"--optimization-metric mcr with --eval-episodes {n_eval_episodes}: a success rate over fewer than "
        f"{MIN_MCR_EPISODES} episodes is too coarse to rank trials"
    )
    if pruner != "none":
        raise ValueError(f"{message}; pass --eval-episodes {MIN_MCR_EPISODES} or more, or --pruner none.")
    warnings.warn(message + ".", stacklevel=2)
