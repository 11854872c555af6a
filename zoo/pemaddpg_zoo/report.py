"""Tables, figures and the markdown report of a comparison study (paper sections 5.1, 5.3, 5.4, 5.6).

Pure post-processing: :func:`load_run` reads what ``train.py`` and ``evaluate.py`` wrote for one run,
and :func:`write_report` turns a :class:`Study` of such results into markdown, CSV, JSON and PNG files.
``compare.py`` decides which runs exist and where; this module never trains anything.

Conventions used in every table:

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
from typing import Any

import numpy as np

from urban_uav.metrics import END_CAUSES, END_DETAILS

__all__ = [
    "END_COUNT_KEYS",
    "METRICS",
    "Budget",
    "RunResult",
    "Study",
    "convergence_episode",
    "display_name",
    "end_counts",
    "load_run",
    "mean_std",
    "moving_average",
    "paired_differences",
    "plot_learning_curves",
    "read_learning_curve",
    "write_report",
]

#: The paper's six evaluation metrics, in its column order.
METRICS = ("MCR", "OAR", "FKR", "FT", "FD", "EP")
_HEADERS = {"MCR": "MCR (%)", "OAR": "OAR (%)", "FKR": "FKR (%)", "FT": "FT (Step)", "FD": "FD (m)", "EP": "EP"}
_DIGITS = {"MCR": 1, "OAR": 1, "FKR": 1, "FT": 1, "FD": 1, "EP": 2}
#: Metrics averaged over successful episodes only, so a seed without success has no value for them.
SUCCESS_ONLY = ("FT", "FD", "EP")
#: Episode counts by end: ``end_<cause>`` for every ``urban_uav`` end cause, then ``end_<detail>`` for what
#: was hit (building, uav) or which side of the airspace was left (floor, ceiling, wall).
END_COUNT_KEYS = tuple(f"end_{cause}" for cause in END_CAUSES) + tuple(
    f"end_{detail}" for details in END_DETAILS.values() for detail in details if detail
)
#: The learning curve of a run: ``train.py``'s evaluations during training, one row per evaluation.
CURVE_FILE = "eval_metrics.csv"


def end_counts(episodes: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """How many episodes ended by each cause and detail (keys :data:`END_COUNT_KEYS`).

    :param episodes: ``episode_metrics`` dicts or evaluation records (``end_cause``, ``end_detail``).
    """
    counts = dict.fromkeys(END_COUNT_KEYS, 0.0)
    for episode in episodes:
        for value in (episode.get("end_cause"), episode.get("end_detail")):
            if value and f"end_{value}" in counts:
                counts[f"end_{value}"] += 1.0
    return counts


def paired_differences(
    records: Sequence[Mapping[str, Any]], reference: Sequence[Mapping[str, Any]]
) -> dict[str, float]:
    """FT, FD and EP of ``records`` against ``reference`` (e.g. the scripted planner's) on the seeds where both
    succeeded: paired, so that a policy that solves only the easy seeds cannot look faster.

    :param records: evaluation episodes with ``seed``, ``MCR`` and the metrics.
    :param reference: the reference's episodes, matched by seed.
    :return: ``n_common`` (seeds where both succeeded), and for each of FT, FD, EP ``d<key>`` (mean of
        records - reference), ``d<key>_std`` and ``<key>_ref`` (the reference's mean on those seeds); NaN
        without a common success.
    """
    succeeded = {int(r["seed"]): r for r in reference if float(r["MCR"]) > 0.5}
    pairs = [(r, succeeded[int(r["seed"])]) for r in records if float(r["MCR"]) > 0.5 and int(r["seed"]) in succeeded]
    out: dict[str, float] = {"n_common": float(len(pairs))}
    for key in SUCCESS_ONLY:
        diff = np.array([float(a[key]) - float(b[key]) for a, b in pairs])
        ref = np.array([float(b[key]) for _, b in pairs])
        out[f"d{key}"] = float(diff.mean()) if pairs else math.nan
        out[f"d{key}_std"] = float(diff.std()) if pairs else math.nan
        out[f"{key}_ref"] = float(ref.mean()) if pairs else math.nan
    return out

_NAMES = {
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
_COLORS = {algo: f"C{i}" for i, algo in enumerate(_NAMES)}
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
    return _NAMES.get(algo, algo)


@dataclass(frozen=True)
class Budget:
    """What every run of a study got, printed on every table so nobody mistakes it for the paper's.

    :param n_timesteps: environment steps per training run.
    :param seeds: training seeds of the comparison and ablation.
    :param eval_episodes: evaluation episodes per run.
    :param scalability_seeds: training seeds of the scalability study.
    :param env_kwargs: env settings shared by all runs (``key:value`` strings).
    :param hyperparams: ``-params`` overrides shared by all runs.
    """

    n_timesteps: int
    seeds: tuple[int, ...]
    eval_episodes: int
    scalability_seeds: tuple[int, ...] = ()
    env_kwargs: tuple[str, ...] = ()
    hyperparams: tuple[str, ...] = ()

    def label(self) -> str:
        """One markdown line stating the budget."""
        seeds = ", ".join(map(str, self.seeds))
        text = (
            f"**Budget: {self.n_timesteps:,} environment steps per training run, training seeds {{{seeds}}}, "
            f"{self.eval_episodes} deterministic evaluation episodes per run** "
            "(the paper trains 500 episodes of up to 1000 steps: these are short-budget numbers, not the paper's)."
        )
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
    return {"timesteps": np.array([float(r["timesteps"]) for r in rows]),
            metric: np.array([float(r[metric]) for r in rows])}  # fmt: skip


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


def _fmt(mean: float, std: float, digits: int) -> str:
    if not math.isfinite(mean):
        return "—"
    if not math.isfinite(std):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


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


# ---------------------------------------------------------------------------------------------- tables


def _markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _seed_count(runs: Sequence[RunResult]) -> str:
    trained = [r for r in runs if r.seed is not None]
    if not trained:
        return "— (not trained)"
    with_success = sum(math.isfinite(r.metrics["FT"]) for r in trained)
    return f"{len(trained)} ({with_success})"


def _metric_rows(groups: Mapping[str, Sequence[RunResult]], ablation: bool) -> tuple[list[list[str]], list[dict]]:
    rows, records = [], []
    for algo, runs in groups.items():
        if not runs:
            continue
        row, record = [display_name(algo, ablation)], {"algo": algo, "n_seeds": len(runs)}
        for m in METRICS:
            mean, std, n = mean_std([r.metrics[m] for r in runs])
            row.append(_fmt(mean, std, _DIGITS[m]))
            record.update({m: mean, f"{m}_std": std, f"{m}_n": n})
        rows.append([*row, _seed_count(runs)])
        records.append(record)
    return rows, records


_METRIC_NOTE = (
    "Values are mean ± sample std over training seeds of each seed's evaluation mean (not over episodes); "
    "MCR, OAR, FKR in % of evaluation episodes; FT, FD, EP over successful episodes only, so seeds without "
    "a success have none (the last column: seeds (of which with ≥ 1 success)). A single value has no ± ."
)


def metrics_table(groups: Mapping[str, Sequence[RunResult]], ablation: bool = False) -> tuple[str, list[dict]]:
    """The paper's comparison (or ablation) table and its numbers.

    :param groups: algo -> runs, in row order.
    :param ablation: name MADDPG "MADDPG-Baseline" and the column "Variant".
    :return: (markdown table, one record per row).
    """
    rows, records = _metric_rows(groups, ablation)
    header = ["Variant" if ablation else "Algorithm", *(_HEADERS[m] for m in METRICS), "Seeds (with success)"]
    return _markdown(header, rows), records


def _aligned_curves(runs: Sequence[RunResult]) -> np.ndarray:
    """Smoothed reward curves of the runs, one row per seed, cut to the shortest run."""
    curves = [moving_average(r.rewards) for r in runs if r.rewards.size]
    if not curves:
        return np.zeros((0, 0))
    length = min(c.size for c in curves)
    return np.stack([c[:length] for c in curves])


def training_table(groups: Mapping[str, Sequence[RunResult]]) -> tuple[str, list[dict]]:
    """The paper's training table (section 5.1): reward, error band, convergence, improvement.

    - *Avg. reward (last 50 episodes)*: each seed's mean team reward over its last 50 training
      episodes (all of them when it had fewer), mean ± std over seeds;
    - *Avg. error band*: the mean, over episodes, of the across-seed std of the smoothed curves, i.e.
      the average half-width of the band in ``training_curves.png``;
    - *Convergence episode*: :func:`convergence_episode` per seed, mean ± std over the seeds that
      converged (how many in brackets), "—" when none did;
    - *Improvement vs baseline*: (R - R_MADDPG) / abs(R_MADDPG) of the seed-mean last-50 reward.

    :param groups: algo -> training runs, in row order.
    :return: (markdown table, one record per row).
    """
    stats = {}
    for algo, runs in groups.items():
        runs = [r for r in runs if r.rewards.size]
        if not runs:
            continue
        last = mean_std([r.rewards[-WINDOW:].mean() for r in runs])
        curves = _aligned_curves(runs)
        band = float(curves.std(axis=0, ddof=1).mean()) if curves.shape[0] > 1 else math.nan
        conv = [convergence_episode(r.rewards) for r in runs]
        conv_stat = mean_std([c for c in conv if c is not None])
        stats[algo] = {
            "algo": algo,
            "avg_reward_last50": last[0],
            "avg_reward_last50_std": last[1],
            "avg_error_band": band,
            "convergence_episode": conv_stat[0],
            "convergence_episode_std": conv_stat[1],
            "n_converged": conv_stat[2],
            "n_seeds": len(runs),
            "episodes_per_seed": [int(r.rewards.size) for r in runs],
        }
    base = stats.get(BASELINE, {}).get("avg_reward_last50", math.nan)
    rows = []
    for algo, s in stats.items():
        s["improvement_vs_baseline"] = (
            (s["avg_reward_last50"] - base) / abs(base) if math.isfinite(base) and base != 0 else math.nan
        )
        conv = _fmt(s["convergence_episode"], s["convergence_episode_std"], 0)
        if s["n_converged"]:
            conv += f" ({s['n_converged']}/{s['n_seeds']})"
        imp = s["improvement_vs_baseline"]
        episodes = s["episodes_per_seed"]
        rows.append(
            [
                display_name(algo, ablation=True),
                _fmt(s["avg_reward_last50"], s["avg_reward_last50_std"], 2),
                _fmt(s["avg_error_band"], math.nan, 2),
                conv,
                "—" if not math.isfinite(imp) else f"{100 * imp:+.2f}%",
                f"{min(episodes)}–{max(episodes)}" if len(set(episodes)) > 1 else str(episodes[0]),
            ]
        )
    header = [
        "Variant",
        "Avg. Reward (Last 50 Episodes)",
        "Avg. Error Band",
        "Convergence Episode",
        "Improvement vs. Baseline",
        "Training episodes per seed",
    ]
    return _markdown(header, rows), list(stats.values())


def scalability_table(scal: Mapping[int, Mapping[str, Sequence[RunResult]]]) -> tuple[str, list[dict]]:
    """Metrics and training wall time per 1000 steps for each number of followers (section 5.4).

    :param scal: n_followers -> algo -> runs.
    :return: (markdown table, one record per row).
    """
    rows, records = [], []
    for n_followers in sorted(scal):
        metric_rows, metric_records = _metric_rows(scal[n_followers], ablation=False)
        for algo, row, record in zip(scal[n_followers], metric_rows, metric_records):
            wall = mean_std([r.seconds_per_1000_steps for r in scal[n_followers][algo]])
            record.update(n_followers=n_followers, s_per_1000_steps=wall[0], s_per_1000_steps_std=wall[1])
            rows.append([str(n_followers), *row[:-1], _fmt(wall[0], wall[1], 1), row[-1]])
            records.append(record)
    header = [
        "Followers",
        "Algorithm",
        *(_HEADERS[m] for m in METRICS),
        "Train wall time / 1000 steps (s)",
        "Seeds (with success)",
    ]
    return _markdown(header, rows), records


def end_causes_table(groups: Mapping[str, Sequence[RunResult]]) -> tuple[str, list[dict]]:
    """Why the evaluation episodes ended: BVR (mean ± std over seeds) beside OAR, and the episodes of all
    seeds by end cause and detail.

    :param groups: algo -> runs, in row order.
    :return: (markdown table, one record per row).
    """
    rows, records = [], []
    for algo, runs in groups.items():
        if not runs:
            continue
        counts = end_counts([e for r in runs for e in r.episodes])
        oar, bvr = mean_std([r.metrics["OAR"] for r in runs]), mean_std([r.metrics.get("BVR", math.nan) for r in runs])
        n = sum(len(r.episodes) for r in runs)
        record = {"algo": algo, "n_episodes": n, "OAR": oar[0], "OAR_std": oar[1], "BVR": bvr[0], "BVR_std": bvr[1],
                  **counts}  # fmt: skip
        cells = []
        for cause in END_CAUSES:
            cell = str(int(counts[f"end_{cause}"]))
            details = [d for d in END_DETAILS[cause] if d]
            if details:
                cell += " (" + ", ".join(f"{d} {int(counts[f'end_{d}'])}" for d in details) + ")"
            cells.append(cell)
        rows.append([display_name(algo), _fmt(*oar[:2], 1), _fmt(*bvr[:2], 1), str(n), *cells])
        records.append(record)
    header = ["Algorithm", "OAR (%)", "BVR (%)", "Episodes", *(c.replace("_", " ") for c in END_CAUSES)]
    return _markdown(header, rows), records


def paired_table(groups: Mapping[str, Sequence[RunResult]], reference: RunResult) -> tuple[str, list[dict]]:
    """FT, FD, EP against the reference (the scripted planner) on the evaluation seeds where both succeeded.

    Per seed: the mean paired difference (run - reference) over the common successes; mean ± std over training
    seeds of those, and the common successes of all seeds together.

    :param groups: algo -> runs, in row order (the reference's own row is skipped).
    :param reference: the reference run (its ``episodes``).
    :return: (markdown table, one record per row).
    """
    rows, records = [], []
    for algo, runs in groups.items():
        if not runs or algo == reference.algo:
            continue
        per_seed = [paired_differences(r.episodes, reference.episodes) for r in runs]
        record: dict[str, Any] = {"algo": algo, "n_common": int(sum(p["n_common"] for p in per_seed)),
                                  "n_seeds_with_common": sum(p["n_common"] > 0 for p in per_seed)}  # fmt: skip
        row = [display_name(algo), f"{record['n_common']} ({record['n_seeds_with_common']}/{len(runs)} seeds)"]
        for m in SUCCESS_ONLY:
            mean, std, _ = mean_std([p[f"d{m}"] for p in per_seed])
            ref, _, _ = mean_std([p[f"{m}_ref"] for p in per_seed])
            record.update({f"d{m}": mean, f"d{m}_std": std, f"{m}_ref": ref})
            row.append(_fmt(mean, std, _DIGITS[m]) + (f" (vs {ref:.{_DIGITS[m]}f})" if math.isfinite(ref) else ""))
        rows.append(row)
        records.append(record)
    header = ["Algorithm", "Common successes", *(f"Δ{_HEADERS[m]}" for m in SUCCESS_ONLY)]
    return _markdown(header, rows), records


# --------------------------------------------------------------------------------------------- figures


def _plot_curves(ax, groups: Mapping[str, Sequence[RunResult]], ablation: bool) -> None:
    for algo, runs in groups.items():
        curves = _aligned_curves(runs)
        if curves.size == 0:
            continue
        episodes = np.arange(1, curves.shape[1] + 1)
        mean = curves.mean(axis=0)
        label = f"{display_name(algo, ablation)} ({curves.shape[0]} seeds)"
        (line,) = ax.plot(episodes, mean, color=_COLORS.get(algo), label=label)
        if curves.shape[0] > 1:
            std = curves.std(axis=0, ddof=1)
            ax.fill_between(episodes, mean - std, mean + std, color=line.get_color(), alpha=0.2)
    ax.set_xlabel("Training episode")
    ax.set_ylabel(f"Team reward ({WINDOW}-episode moving average)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)



def _save_figure(fig: Any, path: Path, title: str) -> None:
    """Title a figure (with the budget), write it as PNG and free it.

    :param fig: the matplotlib figure.
    :param path: PNG to write.
    :param title: the figure's title.
    """
    import matplotlib.pyplot as plt

    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

def plot_training_curves(path: Path, study: Study) -> None:
    """Training curves: mean over seeds ± one std band; one panel per table (comparison, ablation).

    :param path: PNG to write.
    :param study: the study.
    """
    import matplotlib

    matplotlib.use("Agg")  # files only; no display on the machines this runs on
    import matplotlib.pyplot as plt

    panels = [("Algorithm comparison", study.main, False)]
    if study.ablation:
        panels.append(("Ablation", study.ablation, True))
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4.5), squeeze=False)
    for ax, (title, groups, ablation) in zip(axes[0], panels):
        _plot_curves(ax, {a: [r for r in runs if r.rewards.size] for a, runs in groups.items()}, ablation)
        ax.set_title(title)
    b = study.budget
    title = f"Budget: {b.n_timesteps:,} steps per run, seeds {list(b.seeds)} (band: ± 1 std over seeds)"
    _save_figure(fig, path, title)


def plot_learning_curves(
    path: str | Path, groups: Mapping[str, Sequence[RunResult | str | Path]], metric: str = "MCR", title: str = ""
) -> None:
    """Learning curves of several runs: ``metric`` of the evaluations during training against environment
    steps, each seed a thin line, the mean over seeds (at the steps all of them evaluated) a thick one.

    :param path: PNG to write.
    :param groups: label (an ``--algo`` id or any name) -> runs: :class:`RunResult` or ``train.py`` run folders.
    :param metric: a column of ``eval_metrics.csv``.
    :param title: the figure's title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, runs in groups.items():
        folders = [r.run_dir if isinstance(r, RunResult) else r for r in runs]
        curves = [read_learning_curve(folder, metric) for folder in folders if folder is not None]
        curves = [c for c in curves if c["timesteps"].size]
        if not curves:
            continue
        color = _COLORS.get(label)
        for c in curves:
            ax.plot(c["timesteps"], c[metric], color=color, alpha=0.3, linewidth=0.8)
        common = sorted(set.intersection(*(set(c["timesteps"].tolist()) for c in curves)))
        if common:
            mean = [np.mean([c[metric][c["timesteps"] == t][0] for c in curves]) for t in common]
            ax.plot(common, mean, color=color, linewidth=2, label=f"{display_name(label)} ({len(curves)} seeds)")
    ax.set_xlabel("Environment steps")
    ax.set_ylabel(f"{metric} (%)" if metric in ("MCR", "OAR", "BVR", "FKR") else metric)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _save_figure(fig, Path(path), title or f"{metric} of the evaluations during training (thin: one seed)")


def plot_scalability(path: Path, study: Study) -> None:
    """MCR, FKR and training wall time per 1000 steps against the number of followers.

    :param path: PNG to write.
    :param study: the study (its ``scalability`` must be set).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scal = study.scalability or {}
    ns = sorted(scal)
    algos = list(dict.fromkeys(a for n in ns for a in scal[n]))
    panels = [("MCR", "MCR (%)"), ("FKR", "FKR (%)"), ("wall", "Train wall time / 1000 steps (s)")]
    fig, axes = plt.subplots(1, len(panels), figsize=(14, 4))
    for ax, (key, label) in zip(axes, panels):
        for algo in algos:
            stats = []
            for n in ns:
                runs = scal[n].get(algo, [])
                values = [r.seconds_per_1000_steps if key == "wall" else r.metrics[key] for r in runs]
                stats.append(mean_std(values))
            mean = np.array([s[0] for s in stats])
            std = np.nan_to_num(np.array([s[1] for s in stats]))
            if np.isfinite(mean).any():
                ax.errorbar(
                    ns, mean, yerr=std, marker="o", capsize=3, color=_COLORS.get(algo), label=display_name(algo)
                )
        ax.set_xlabel("Followers")
        ax.set_ylabel(label)
        ax.set_xticks(ns)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    b = study.budget
    _save_figure(fig, path, f"Scalability, budget: {b.n_timesteps:,} steps per run, seeds {list(b.scalability_seeds)}")


# ---------------------------------------------------------------------------------------------- report


def _write(path: Path, text: str) -> None:
    path.write_text(text)


def _write_csv(path: Path, records: Sequence[Mapping]) -> None:
    keys = list(dict.fromkeys(k for r in records for k in r))
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(records)


def json_safe(obj: Any) -> Any:
    """``obj`` with NaN and infinities as None: JSON has no NaN, so that any JSON reader loads the file."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


def _per_run_records(study: Study) -> list[dict]:
    seen, records = set(), []
    groups = [("main", None, study.main), ("ablation", None, study.ablation or {})]
    groups += [("scalability", n, g) for n, g in (study.scalability or {}).items()]
    for part, n_followers, group in groups:
        for algo, runs in group.items():
            for r in runs:
                key = (id(r), part if part == "scalability" else "")
                if key in seen:
                    continue
                seen.add(key)
                records.append(
                    {
                        "part": part,
                        "n_followers": n_followers,
                        "algo": algo,
                        "seed": r.seed,
                        **r.metrics,
                        "train_episodes": int(r.rewards.size),
                        "num_timesteps": r.num_timesteps,
                        "wall_time_s": r.wall_time_s,
                        "s_per_1000_steps": r.seconds_per_1000_steps,
                    }
                )
    return records


def write_report(out_dir: Path, study: Study) -> list[Path]:
    """Write every table (markdown + CSV), figure, ``summary.json`` and ``report.md`` of a study.

    :param out_dir: output folder (created).
    :param study: the results.
    :return: the files written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    budget = study.budget.label()
    written: list[Path] = []
    summary: dict = {"budget": study.budget.__dict__, "missing_runs": study.missing}
    sections: list[tuple[str, str, str]] = []  # (title, file name, body)

    def emit(name: str, title: str, intro: str, table: str, records: list[dict]) -> None:
        body = f"{intro}\n\n{budget}\n\n{table}"
        _write(out_dir / f"{name}.md", f"# {title}\n\n{body}")
        _write_csv(out_dir / f"{name}.csv", records)
        written.extend([out_dir / f"{name}.md", out_dir / f"{name}.csv"])
        summary[name] = records
        sections.append((title, f"{name}.md", body))

    table, records = metrics_table(study.main)
    emit(
        "comparison", "Performance comparison of different algorithms (paper section 5.3)", _METRIC_NOTE, table, records
    )
    if study.ablation:
        table, records = metrics_table(study.ablation, ablation=True)
        intro = _METRIC_NOTE + ' The paper\'s "MADDPG-Entropy" row is left out: the paper never defines it.'
        emit("ablation", "Ablation experiment (paper section 5.6)", intro, table, records)

    with_episodes = {a: runs for a, runs in study.main.items() if any(r.episodes for r in runs)}
    if with_episodes:
        table, records = end_causes_table(with_episodes)
        intro = (
            "How the evaluation episodes ended, all seeds together: success, collision (with a building or another "
            "UAV), out of bounds (through the floor, the ceiling or a side wall), timeout. OAR counts both "
            "collisions and airspace exits as failures; BVR is the share of episodes ended by an airspace exit "
            "(mean ± std over seeds)."
        )
        emit("end_causes", "End causes of the evaluation episodes", intro, table, records)
    reference = next((r for r in study.main.get("scripted", []) if r.episodes), None)
    if reference is not None and len(with_episodes) > 1:
        table, records = paired_table(with_episodes, reference)
        intro = (
            "FT, FD and EP against the scripted planner, paired: only the evaluation seeds where both the run and "
            "the planner completed the mission count (the column Common successes: all seeds together, and how "
            "many seeds had one). Δ = run − planner, averaged over those seeds per training seed; mean ± std over "
            "training seeds; the planner's own mean on them in brackets. Negative ΔFT: shorter missions."
        )
        emit("paired", "Paired comparison with the scripted planner", intro, table, records)

    # one table for both parts, the full algorithm last as in the paper
    groups = {**study.main, **(study.ablation or {})}
    order = sorted(groups, key=lambda a: a == "pemaddpg")
    trained = {a: groups[a] for a in order if any(r.rewards.size for r in groups[a])}
    if trained:
        table, records = training_table(trained)
        intro = (
            f"Team reward per training episode. Avg. reward: mean over each seed's last {WINDOW} training episodes, "
            f"± std over seeds. Avg. error band: mean over episodes of the across-seed std of the {WINDOW}-episode "
            "moving average (the band's half-width in the figure). Convergence episode: the first episode after "
            f"which the {WINDOW}-episode moving average stays within ± {100 * CONVERGENCE_TOLERANCE:.0f} % of its "
            "whole range around its final value, needing at least one more window of stability; mean ± std over "
            "the seeds that converged (converged/all), — when none did. Improvement: (R − R_MADDPG) / |R_MADDPG|. "
            "Algorithms see different episode counts for the same step budget (episodes end early on crashes)."
        )
        emit("training", "Comparative analysis of the training process (paper section 5.1)", intro, table, records)
        plot_training_curves(out_dir / "training_curves.png", study)
        written.append(out_dir / "training_curves.png")

    trained_runs = {a: [r for r in runs if r.run_dir is not None] for a, runs in groups.items()}
    if any(read_learning_curve(r.run_dir)["timesteps"].size for runs in trained_runs.values() for r in runs):
        b = study.budget
        plot_learning_curves(out_dir / "learning_curves.png", {a: r for a, r in trained_runs.items() if r},
                             title=f"MCR of the evaluations during training, budget {b.n_timesteps:,} steps, "
                                   f"seeds {list(b.seeds)} (thin: one seed)")  # fmt: skip
        written.append(out_dir / "learning_curves.png")
        sections.append(("Learning curves", "learning_curves.png", (
            "MCR of the deterministic evaluations during training (`train.py --eval-freq`, one episode per "
            "validation seed, disjoint from the final evaluation's seeds) against environment steps.")))

    if study.scalability:
        table, records = scalability_table(study.scalability)
        intro = (
            _METRIC_NOTE
            + " Wall time: training seconds per 1000 environment steps (several runs shared the CPU at once, "
            "so it is an upper bound on a quiet machine's)."
        )
        emit("scalability", "Scalability verification (paper section 5.4)", intro, table, records)
        plot_scalability(out_dir / "scalability.png", study)
        written.append(out_dir / "scalability.png")

    summary["runs"] = _per_run_records(study)
    with open(out_dir / "summary.json", "w") as f:
        json.dump(json_safe(summary), f, indent=2)
    written.append(out_dir / "summary.json")

    lines = ["# Comparison study report", "", budget, ""]
    lines += [f"- [{title}]({name})" for title, name, _ in sections]
    lines += ["- Numbers: `summary.json` and one CSV per table.", ""]
    if study.missing:
        lines += ["**Runs without results** (failed, interrupted or not run; left out of the tables):", ""]
        lines += [f"- {m}" for m in study.missing] + [""]
    figures = {"training.md": "training_curves.png", "scalability.md": "scalability.png",
               "learning_curves.png": "learning_curves.png"}  # fmt: skip
    for title, name, body in sections:
        lines += [f"## {title}", "", body.replace(budget + "\n\n", ""), ""]
        if name in figures:
            lines += [f"![{title}]({figures[name]})", ""]
    _write(out_dir / "report.md", "\n".join(lines))
    written.append(out_dir / "report.md")
    return written


def main(argv: Sequence[str] | None = None) -> Path:
    """``python zoo/report.py -o curves.png PE-MADDPG=logs/pemaddpg/urban_inspection_v1_1,logs/... MADDPG=...``:
    the learning curves of several runs (:func:`plot_learning_curves`)."""
    import argparse

    parser = argparse.ArgumentParser(description="Learning curves (a metric against environment steps) of runs.")
    parser.add_argument("groups", nargs="+", metavar="LABEL=RUN_DIR[,RUN_DIR...]", help="one curve group per label")
    parser.add_argument("-o", "--output", required=True, help="the PNG to write")
    parser.add_argument("--metric", default="MCR", help="a column of eval_metrics.csv (default MCR)")
    args = parser.parse_args(argv)
    groups = {}
    for item in args.groups:
        label, sep, folders = item.partition("=")
        if not sep or not folders:
            parser.error(f"{item!r} is not LABEL=RUN_DIR[,RUN_DIR...]")
        groups[label] = [Path(folder) for folder in folders.split(",")]
    plot_learning_curves(args.output, groups, metric=args.metric)
    print(f"Wrote {args.output}")
    return Path(args.output)
