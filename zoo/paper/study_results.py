"""What one comparison run left behind and the statistics of the tables: :func:`load_run` reads what ``train.py``
and ``evaluate.py`` wrote for one run into a :class:`RunResult`; a :class:`Study` groups them the way the
tables do. Pure post-processing (``compare.py`` imports it). rl_zoo3's plots read rewards from
Monitor files; the paper's six metrics over seeds are this project's own.

Conventions used in every table and figure:

- a run's *per-seed value* of a metric is its evaluation aggregate (MCR, OAR, FKR in % over the
  evaluation episodes; FT, FD, EP means over its successful evaluation episodes, missing when none);
- ``mean +- std`` is the mean and the sample standard deviation (ddof=1) over training seeds of those
  per-seed values, never over episodes; a single seed shows the mean alone;
- training curves are the team reward of each finished training episode, smoothed by a trailing
  50-episode moving average (shorter at the start), averaged over seeds episode by episode up to the
  shortest seed's episode count.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pemaddpg_zoo.episodes import METRIC_KEYS
from pemaddpg_zoo.seeds import DEFAULT_EVALUATION_SPLIT, EVALUATION_SPLITS

#: The paper's six evaluation metrics, in its column order (the zoo's :data:`~pemaddpg_zoo.episodes.METRIC_KEYS`).
METRICS = METRIC_KEYS
#: The learning curve of a run: ``train.py``'s evaluations during training, one row per evaluation.
CURVE_FILE = "eval_metrics.csv"


ALGO_NAMES = {
    "ddpg": "DDPG",
    "mappo": "MAPPO",
    "maddpg": "MADDPG",
    "pemaddpg": "PE-MADDPG",
    "maddpg_per": "MADDPG-PER",
    "maddpg_noise": "MADDPG-Noise",
    "maddpg_attention": "MADDPG-Attention",
    "scripted": "Scripted planner",
}
#: One colour per algorithm in every figure, so a curve is recognised across panels.
COLORS = {algo: f"C{i}" for i, algo in enumerate(ALGO_NAMES)}
#: The MADDPG baseline every improvement is measured against.
BASELINE = "maddpg"
#: Window of the moving average, of "the last N episodes" and of the convergence test (the paper's 50).
WINDOW = 50
#: Half-width of the convergence band, as a fraction of the moving average's whole range.
CONVERGENCE_TOLERANCE = 0.05


def display_name(algo: str, ablation: bool = False) -> str:
    """The paper's name of an algorithm (``MADDPG-Baseline`` for MADDPG in the ablation tables).

    :param algo: ``--algo`` id.
    :param ablation: name it as an ablation variant.
    """
    if ablation and algo == BASELINE:
        return "MADDPG-Baseline"
    return ALGO_NAMES.get(algo, algo)


#: :attr:`EvaluatedModel.kind` values: the final model, ``best_model.zip``, a snapshot selected on a metric.
MODEL_KINDS = ("final", "best", "selected")
#: The budget line's sentence on the evaluation seeds (``EvaluatedModel.split``).
SPLIT_LABELS = {
    "dev": "",
    "validation": " Every run is evaluated on the **validation seeds** (those of its learning curves), not the dev "
    "seeds.",
    "test": " Every run is evaluated on the **test seeds** (the block kept for the final test; each use is logged in "
    "the run's `test_split_uses.jsonl`), not the dev seeds.",
}


@dataclass(frozen=True)
class EvaluatedModel:
    """Which model of each trained run a study evaluates (the untrained planner has its one evaluation only).

    :param kind: ``"final"`` (the model at the end of training), ``"best"`` (``best_model.zip``, the best
        validation mean reward: ``--load-best``) or ``"selected"`` (the snapshot at the best validation value
        of ``metric``: ``--select-checkpoint``).
    :param metric: the selection metric, for ``"selected"`` only (e.g. ``"MCR"``).
    :param split: the episode seeds it is evaluated on (``evaluate.py --split``): ``"dev"``, ``"validation"`` or
        ``"test"`` (each use logged by ``evaluate.py``); another split than dev has its own folders.
    """

    kind: str = "final"
    metric: str | None = None
    split: str = DEFAULT_EVALUATION_SPLIT

    def __post_init__(self) -> None:
        if self.kind not in MODEL_KINDS:
            raise ValueError(f"kind must be one of {MODEL_KINDS}, got {self.kind!r}")
        if self.split not in EVALUATION_SPLITS:
            raise ValueError(f"split must be one of {EVALUATION_SPLITS}, got {self.split!r}")
        if (self.kind == "selected") != (self.metric is not None):
            raise ValueError(f"a metric goes with kind 'selected' and only with it, got {self.kind!r}, {self.metric!r}")

    @classmethod
    def from_flags(
        cls, load_best: bool, select_checkpoint: str | None, split: str = DEFAULT_EVALUATION_SPLIT
    ) -> EvaluatedModel:
        """From ``--load-best`` and ``--select-checkpoint METRIC`` (at most one of them) and ``--eval-split``."""
        if load_best and select_checkpoint:
            raise ValueError("--load-best and --select-checkpoint choose the model two ways: pass one of them")
        if load_best:
            return cls("best", split=split)
        return cls("selected", select_checkpoint, split) if select_checkpoint else cls(split=split)

    def of_planner(self) -> EvaluatedModel:
        """What the untrained planner plays instead: itself, on the same seeds."""
        return EvaluatedModel(split=self.split)

    @property
    def _split_suffix(self) -> str:
        return "" if self.split == DEFAULT_EVALUATION_SPLIT else f"_{self.split}"

    @property
    def eval_dir_name(self) -> str:
        """The run's evaluation folder: ``eval``, ``eval_best`` or ``eval_select_<metric>``, then ``_<split>`` for
        another split than dev (``eval_test``)."""
        name = {"final": "eval", "best": "eval_best"}.get(self.kind, f"eval_select_{self.metric}")
        return name + self._split_suffix

    @property
    def report_subdir(self) -> str:
        """Where the study's report goes under its output folder: ``""`` (the top), ``best_model`` or
        ``selected_<metric>``; under ``<split>/`` for another split than dev (``test``, ``test/best_model``)."""
        subdir = {"final": "", "best": "best_model"}.get(self.kind, f"selected_{self.metric}")
        if self.split == DEFAULT_EVALUATION_SPLIT:
            return subdir
        return f"{self.split}/{subdir}" if subdir else self.split

    @property
    def needs_snapshots(self) -> bool:
        """Training must keep a snapshot at every evaluation, so that the selected one exists."""
        return self.kind == "selected"

    def evaluate_flags(self) -> list[str]:
        """The ``evaluate.py`` flags that load this model and pick its seeds."""
        split = ["--split", self.split]
        if self.kind == "best":
            return ["--load-best", *split]
        return ["--select-checkpoint", str(self.metric), *split] if self.kind == "selected" else split

    def label(self) -> str:
        """The budget line's sentences on it (``""`` for the final model on the dev seeds)."""
        return self._model_label() + SPLIT_LABELS[self.split]

    def _model_label(self) -> str:
        if self.kind == "best":
            return (
                " Each trained run is evaluated on its **best validation model** (`best_model.zip`: the highest "
                "mean reward of the evaluations during training, on validation seeds disjoint from the evaluation "
                "seeds), not on its final model."
            )
        if self.kind == "selected":
            return (
                f" Each trained run is evaluated on its **snapshot at the best validation {self.metric}** (the "
                "evaluations during training, on validation seeds disjoint from the evaluation seeds; ties: the "
                "higher mean reward), not on its final model."
            )
        return ""


@dataclass(frozen=True)
class Budget:
    """What every run of a study got, printed on every table so nobody mistakes it for the paper's.

    :param n_timesteps: environment steps per training run.
    :param seeds: training seeds of the comparison and ablation.
    :param eval_episodes: evaluation episodes per run.
    :param scalability_seeds: training seeds of the scalability study.
    :param env_kwargs: env settings shared by all runs (``key:value`` strings).
    :param hyperparams: ``-params`` overrides shared by all runs.
    :param model: which model of each trained run was evaluated (the final one by default).
    """

    n_timesteps: int
    seeds: tuple[int, ...]
    eval_episodes: int
    scalability_seeds: tuple[int, ...] = ()
    env_kwargs: tuple[str, ...] = ()
    hyperparams: tuple[str, ...] = ()
    model: EvaluatedModel = EvaluatedModel()

    def label(self) -> str:
        """One markdown line stating the budget."""
        seeds = ", ".join(map(str, self.seeds))
        text = (
            f"**Budget: {self.n_timesteps:,} environment steps per training run, training seeds {{{seeds}}}, "
            f"{self.eval_episodes} deterministic evaluation episodes per run** "
            "(the paper trains 500 episodes of up to 1000 steps: these are short-budget numbers, not the paper's)."
        )
        text += self.model.label()
        if self.env_kwargs:
            text += f" Env settings: `{' '.join(self.env_kwargs)}`."
        if self.hyperparams:
            text += f" Hyperparameter overrides: `{' '.join(self.hyperparams)}`."
        return text


@dataclass
class RunResult:
    """What one run left behind.

    :param algo: ``--algo`` id.
    :param seed: training seed (None for the scripted planner, which is not trained).
    :param metrics: the evaluation aggregate (keys of :data:`METRICS`, MCR/OAR/FKR in %).
    :param rewards: team reward of each finished training episode, in order (empty when not trained).
    :param wall_time_s: training wall time (None when not trained).
    :param num_timesteps: training environment steps (None when not trained).
    :param episodes: the evaluation's episodes (seed, MCR, FT, ..., end_cause, end_detail), for the end
        causes and the paired comparison with the planner.
    :param run_dir: the ``train.py`` run folder (None when not trained), read for the learning curves.
    """

    algo: str
    seed: int | None
    metrics: dict[str, float]
    rewards: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wall_time_s: float | None = None
    num_timesteps: int | None = None
    episodes: list[dict] = field(default_factory=list)
    run_dir: Path | None = None

    @property
    def seconds_per_1000_steps(self) -> float:
        """Training wall time per 1000 environment steps (NaN when not trained)."""
        if not self.wall_time_s or not self.num_timesteps:
            return math.nan
        return 1000.0 * self.wall_time_s / self.num_timesteps


@dataclass
class Study:
    """All results of one comparison study, grouped the way the tables are.

    :param budget: the shared budget.
    :param main: algo -> runs (one per seed) of the comparison table, in table order.
    :param ablation: algo -> runs of the ablation table, or None when the study had no ablation.
    :param scalability: n_followers -> algo -> runs, or None when the study had no scalability part.
    :param missing: one line per planned run that has no result (failed, interrupted or not run).
    """

    budget: Budget
    main: dict[str, list[RunResult]]
    ablation: dict[str, list[RunResult]] | None = None
    scalability: dict[int, dict[str, list[RunResult]]] | None = None
    missing: list[str] = field(default_factory=list)


def _read_json(path: Path) -> dict:
    try:
        with open(path) as f:
            return json.load(f)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON: {err}") from None


def _metric(value: object) -> float:
    # evaluate.py may write a missing FT/FD/EP (no successful episode) as null or NaN
    return math.nan if value is None else float(value)


def load_run(eval_json: Path, run_dir: Path | None = None, seed: int | None = None) -> RunResult:
    """Read one run: its ``eval_metrics.json`` and, when trained, its run folder.

    :param eval_json: ``eval_metrics.json`` written by ``evaluate.py``.
    :param run_dir: ``<log>/<algo>/<env>_<id>/`` with ``episodes.csv`` and ``training_complete.json``
        (None for the scripted planner).
    :param seed: training seed, used when the run folder does not say (scripted: None).
    :raises ValueError: when a file lacks a field the tables need.
    """
    ev = _read_json(Path(eval_json))
    aggregate = ev.get("aggregate")
    if not isinstance(aggregate, Mapping):
        raise ValueError(f"{eval_json} has no 'aggregate' object")
    missing = [m for m in METRICS if m not in aggregate]
    if missing:
        raise ValueError(f"{eval_json}: aggregate lacks {missing}")
    result = RunResult(algo=str(ev.get("algo", "?")), seed=seed, metrics={m: _metric(aggregate[m]) for m in METRICS})
    result.metrics["BVR"] = _metric(aggregate.get("BVR"))
    result.episodes = list(ev.get("episodes") or [])
    if run_dir is None:
        return result
    run_dir = Path(run_dir)
    done = _read_json(run_dir / "training_complete.json")
    result.algo = str(done.get("algo", result.algo))
    result.seed = done.get("seed", seed)
    result.wall_time_s = float(done["wall_time_s"])
    result.num_timesteps = int(done["num_timesteps"])
    with open(run_dir / "episodes.csv", newline="") as f:
        reader = csv.DictReader(f)
        if "team_reward" not in (reader.fieldnames or []):
            raise ValueError(f"{run_dir / 'episodes.csv'} has no team_reward column (columns: {reader.fieldnames})")
        result.rewards = np.array([float(row["team_reward"]) for row in reader])
    result.run_dir = run_dir
    return result


def read_learning_curve(run_dir: str | Path, metric: str = "MCR") -> dict[str, np.ndarray]:
    """A run's learning curve: ``metric`` of each evaluation during training against environment steps.

    :param run_dir: a ``train.py`` run folder (its ``eval_metrics.csv``).
    :param metric: a column of ``eval_metrics.csv`` (MCR, OAR, BVR, FKR, ..., mean_reward).
    :return: ``{"timesteps": ..., metric: ...}`` (empty arrays without evaluations).
    """
    path = Path(run_dir) / CURVE_FILE
    rows = []
    if path.is_file():
        with open(path, newline="") as f:
            rows = [row for row in csv.DictReader(f) if row.get(metric) not in (None, "")]
    return {
        "timesteps": np.array([float(r["timesteps"]) for r in rows]),
        metric: np.array([float(r[metric]) for r in rows]),
    }


def mean_std(values: Sequence[float]) -> tuple[float, float, int]:
    """Mean and sample standard deviation of the finite values, and how many there were.

    :param values: one value per seed (NaN where a seed has none).
    :return: (mean, std, n); mean NaN when n == 0, std NaN when n < 2.
    """
    arr = np.asarray(values, dtype=float)
    arr = arr[np.isfinite(arr)]
    if arr.size == 0:
        return math.nan, math.nan, 0
    return float(arr.mean()), float(arr.std(ddof=1)) if arr.size > 1 else math.nan, int(arr.size)


def moving_average(x: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """Trailing moving average, over the episodes seen so far while fewer than ``window``.

    :param x: values per episode.
    :param window: window length (>= 1).
    """
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    x = np.asarray(x, dtype=float)
    csum = np.concatenate([[0.0], np.cumsum(x)])
    idx = np.arange(1, x.size + 1)
    start = np.maximum(idx - window, 0)
    return (csum[idx] - csum[start]) / (idx - start)


def convergence_episode(
    rewards: np.ndarray, window: int = WINDOW, tolerance: float = CONVERGENCE_TOLERANCE
) -> int | None:
    """First episode after which the moving average stays within a band around its final value.

    Only full windows count (episodes ``window`` onwards), so the noisy start neither sets the band
    nor counts as converged. The band's half-width is ``tolerance`` times the full-window moving
    average's whole range (max - min). A run counts as converged only if it then stays in the band
    for at least one more window; otherwise (or with fewer than ``2 * window`` episodes) None.

    :param rewards: team reward per episode.
    :param window: moving-average window.
    :param tolerance: band half-width as a fraction of the range.
    :return: 1-based episode number, or None when not converged within the run.
    """
    rewards = np.asarray(rewards, dtype=float)
    if rewards.size < 2 * window:
        return None
    ma = moving_average(rewards, window)[window - 1 :]  # ma[i] is episode i + window (1-based)
    band = tolerance * (ma.max() - ma.min())
    outside = np.flatnonzero(np.abs(ma - ma[-1]) > band)
    first = 0 if outside.size == 0 else int(outside[-1]) + 1
    if ma.size - first < window:
        return None
    return first + window


def aligned_curves(runs: Sequence[RunResult]) -> np.ndarray:
    """Smoothed reward curves of the runs, one row per seed, cut to the shortest run."""
    curves = [moving_average(r.rewards) for r in runs if r.rewards.size]
    if not curves:
        return np.zeros((0, 0))
    length = min(c.size for c in curves)
    return np.stack([c[:length] for c in curves])
