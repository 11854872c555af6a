"""The pre-registered comparisons of ``results/PROTOCOL.md``, computed from a study's ``summary.json``.

Each comparison is an algorithm against MADDPG on one metric, over the per-seed values (one value per training
seed: the mean of that run's evaluation episodes): the difference of the means, a 95 % bootstrap interval of it
(the seeds of each arm resampled with replacement), Welch's t-test (two-sided) and Holm's correction over the
family of comparisons. Nothing is chosen after seeing the data: the family is :data:`COMPARISONS`.

Usage::

    python zoo/paper/protocol_tests.py logs/study_v2/test/summary.json     # prints the table and writes
                                                                           # protocol_tests.md beside the summary
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from study_results import BASELINE

#: (algorithm, metric) against MADDPG, in the protocol's order: the primary pair, then the ablation's modules.
COMPARISONS: tuple[tuple[str, str], ...] = (
    ("pemaddpg", "MCR"),
    ("pemaddpg", "FKR"),
    ("maddpg_per", "MCR"),
    ("maddpg_noise", "MCR"),
    ("maddpg_attention", "MCR"),
)
BOOTSTRAP_RESAMPLES = 10_000
ALPHA = 0.05


@dataclass(frozen=True)
class Comparison:
    """One algorithm against the baseline on one metric.

    :param algo: the algorithm.
    :param metric: the metric (e.g. ``"MCR"``).
    :param values: its per-seed values.
    :param baseline: the baseline's per-seed values.
    :param difference: mean(values) - mean(baseline).
    :param interval: the 95 % bootstrap interval of the difference.
    :param p_value: Welch's two-sided p-value.
    :param p_holm: the Holm-adjusted p-value over the family.
    """

    algo: str
    metric: str
    values: tuple[float, ...]
    baseline: tuple[float, ...]
    difference: float
    interval: tuple[float, float]
    p_value: float
    p_holm: float = math.nan


def per_seed_values(runs: Sequence[Mapping], algo: str, metric: str) -> tuple[float, ...]:
    """The metric of each training seed of ``algo`` in the base setting (one run per seed).

    :raises ValueError: a seed without the metric, or none at all.
    """
    by_seed: dict[int, float] = {}
    for run in runs:
        if run["algo"] == algo and run.get("n_followers") is None:
            if run.get(metric) is None:
                raise ValueError(f"{algo} seed {run['seed']} has no {metric}: the protocol reads every seed")
            by_seed[int(run["seed"])] = float(run[metric])
    if not by_seed:
        raise ValueError(f"the summary has no run of {algo}: run the study's whole grid first")
    return tuple(by_seed[seed] for seed in sorted(by_seed))


def bootstrap_interval(a: Sequence[float], b: Sequence[float], resamples: int, seed: int = 0) -> tuple[float, float]:
    """95 % percentile interval of mean(a) - mean(b), each sample resampled with replacement."""
    rng = np.random.default_rng(seed)
    a_, b_ = np.asarray(a), np.asarray(b)
    diffs = rng.choice(a_, (resamples, a_.size)).mean(axis=1) - rng.choice(b_, (resamples, b_.size)).mean(axis=1)
    low, high = np.percentile(diffs, [2.5, 97.5])
    return float(low), float(high)


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values, in the order given."""
    order = sorted(range(len(p_values)), key=lambda i: p_values[i])
    adjusted = [0.0] * len(p_values)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (len(p_values) - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted


def compare(runs: Sequence[Mapping], comparisons: Sequence[tuple[str, str]] = COMPARISONS) -> list[Comparison]:
    """Every comparison of the family, Holm-adjusted together."""
    results = []
    for algo, metric in comparisons:
        values, baseline = per_seed_values(runs, algo, metric), per_seed_values(runs, BASELINE, metric)
        if min(len(values), len(baseline)) < 2:
            raise ValueError(
                f"{algo} against {BASELINE} on {metric}: Welch's test needs at least 2 seeds per arm, the summary "
                f"has {len(values)} and {len(baseline)}: train more seeds (compare.py --seeds)"
            )
        p = float(stats.ttest_ind(values, baseline, equal_var=False).pvalue)
        difference = float(np.mean(values) - np.mean(baseline))
        interval = bootstrap_interval(values, baseline, BOOTSTRAP_RESAMPLES)
        results.append(Comparison(algo, metric, values, baseline, difference, interval, p))
    adjusted = holm([r.p_value for r in results])
    return [Comparison(**{**r.__dict__, "p_holm": p}) for r, p in zip(results, adjusted, strict=True)]


def to_markdown(results: Sequence[Comparison]) -> str:
    """The table of the family."""
    lines = [
        f"Against {BASELINE}, over training seeds: difference of the means, 95 % bootstrap interval "
        f"({BOOTSTRAP_RESAMPLES} resamples), Welch's two-sided p, Holm-adjusted p over the {len(results)} "
        f"comparisons; significant where the adjusted p < {ALPHA}.",
        "",
        "| algorithm | metric | per-seed values | MADDPG per seed | difference | 95 % interval | p | p (Holm) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        values = ", ".join(f"{v:.1f}" for v in r.values)
        baseline = ", ".join(f"{v:.1f}" for v in r.baseline)
        lines.append(
            f"| {r.algo} | {r.metric} | {values} | {baseline} | {r.difference:+.1f} | "
            f"[{r.interval[0]:+.1f}, {r.interval[1]:+.1f}] | {r.p_value:.3g} | {r.p_holm:.3g} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("summary", type=Path, help="the study's summary.json (compare.py's report)")
    args = parser.parse_args(argv)
    runs = json.loads(args.summary.read_text())["runs"]
    try:
        table = to_markdown(compare(runs))
    except ValueError as error:  # an incomplete study: say what is missing, without a traceback
        parser.error(str(error))
    print(table)
    out = args.summary.parent / "protocol_tests.md"
    print(f"{'overwrote' if out.exists() else 'wrote'} {out}")
    out.write_text(table)
    return out


if __name__ == "__main__":
    main()
