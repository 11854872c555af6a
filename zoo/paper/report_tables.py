"""The paper's tables of a comparison study (sections 5.1, 5.3, 5.4, 5.6) as markdown and records, from
``study_results.RunResult`` groups (conventions: ``study_results.py``).
rl_zoo3 has no tables of the paper's metrics.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from pemaddpg_zoo.episodes import SUCCESS_ONLY, end_counts, paired_differences
from study_results import (
    BASELINE,
    METRICS,
    WINDOW,
    RunResult,
    aligned_curves,
    convergence_episode,
    display_name,
    mean_std,
)
from urban_uav.metrics import END_CAUSES, END_DETAILS

HEADERS = {"MCR": "MCR (%)", "OAR": "OAR (%)", "FKR": "FKR (%)", "FT": "FT (Step)", "FD": "FD (m)", "EP": "EP"}
DIGITS = {"MCR": 1, "OAR": 1, "FKR": 1, "FT": 1, "FD": 1, "EP": 2}


def fmt(mean: float, std: float, digits: int) -> str:
    if not math.isfinite(mean):
        return "—"
    if not math.isfinite(std):
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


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
            row.append(fmt(mean, std, DIGITS[m]))
            record.update({m: mean, f"{m}_std": std, f"{m}_n": n})
        rows.append([*row, _seed_count(runs)])
        records.append(record)
    return rows, records


METRIC_NOTE = (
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
    header = ["Variant" if ablation else "Algorithm", *(HEADERS[m] for m in METRICS), "Seeds (with success)"]
    return _markdown(header, rows), records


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
        curves = aligned_curves(runs)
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
        conv = fmt(s["convergence_episode"], s["convergence_episode_std"], 0)
        if s["n_converged"]:
            conv += f" ({s['n_converged']}/{s['n_seeds']})"
        imp = s["improvement_vs_baseline"]
        episodes = s["episodes_per_seed"]
        rows.append(
            [
                display_name(algo, ablation=True),
                fmt(s["avg_reward_last50"], s["avg_reward_last50_std"], 2),
                fmt(s["avg_error_band"], math.nan, 2),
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
            rows.append([str(n_followers), *row[:-1], fmt(wall[0], wall[1], 1), row[-1]])
            records.append(record)
    header = [
        "Followers",
        "Algorithm",
        *(HEADERS[m] for m in METRICS),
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
        record = {
            "algo": algo,
            "n_episodes": n,
            "OAR": oar[0],
            "OAR_std": oar[1],
            "BVR": bvr[0],
            "BVR_std": bvr[1],
            **counts,
        }
        cells = []
        for cause in END_CAUSES:
            cell = str(int(counts[f"end_{cause}"]))
            details = [d for d in END_DETAILS[cause] if d]
            if details:
                cell += " (" + ", ".join(f"{d} {int(counts[f'end_{d}'])}" for d in details) + ")"
            cells.append(cell)
        rows.append([display_name(algo), fmt(*oar[:2], 1), fmt(*bvr[:2], 1), str(n), *cells])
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
        record: dict[str, Any] = {
            "algo": algo,
            "n_common": int(sum(p["n_common"] for p in per_seed)),
            "n_seeds_with_common": sum(p["n_common"] > 0 for p in per_seed),
        }
        row = [display_name(algo), f"{record['n_common']} ({record['n_seeds_with_common']}/{len(runs)} seeds)"]
        for m in SUCCESS_ONLY:
            mean, std, _ = mean_std([p[f"d{m}"] for p in per_seed])
            ref, _, _ = mean_std([p[f"{m}_ref"] for p in per_seed])
            record.update({f"d{m}": mean, f"d{m}_std": std, f"{m}_ref": ref})
            row.append(fmt(mean, std, DIGITS[m]) + (f" (vs {ref:.{DIGITS[m]}f})" if math.isfinite(ref) else ""))
        rows.append(row)
        records.append(record)
    header = ["Algorithm", "Common successes", *(f"Δ{HEADERS[m]}" for m in SUCCESS_ONLY)]
    return _markdown(header, rows), records
