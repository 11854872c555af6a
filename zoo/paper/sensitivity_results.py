"""The sensitivity study's grid points and results (paper section 5.2): point names, a grid's trials merged
into (point, seed) cells, one table and plot per parameter, fANOVA importances of the all-at-once study,
and ``report.md``. rl_zoo3 has no sensitivity study, and Optuna's own plots show one study's trials, not a
one-at-a-time grid's per-parameter curves over seeds.
"""

from __future__ import annotations

import ast
import csv
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import optuna
from optuna.trial import FrozenTrial, TrialState

#: The point every parameter's grid shares: all at their defaults.
DEFAULT_POINT = "default"
#: Parameters plotted and sampled on a log scale.
LOG_SCALE = {"noise_sigma_step", "noise_sigma_min", "learning_rate", "critic_learning_rate", "batch_size", "tau"}


def point_name(param: str, value: Any) -> str:
    """``"learning_rate=0.0003"``; :func:`parse_point` reads it back."""
    return f"{param}={value!r}"


def parse_point(point: str) -> dict[str, Any]:
    """``"default"`` -> ``{}``; ``"learning_rate=0.0003"`` -> ``{"learning_rate": 0.0003}``."""
    if point == DEFAULT_POINT:
        return {}
    param, sep, value = point.partition("=")
    if not sep:
        raise ValueError(f"Malformed sensitivity point {point!r}: expected 'default' or PARAM=VALUE.")
    return {param: ast.literal_eval(value)}


@dataclass
class Cell:
    """One (point, seed) of the grid after merging duplicates."""

    point: str
    seed: int
    value: float
    trial: int
    duplicates: int


def merge_trials(trials: Sequence[FrozenTrial]) -> dict[tuple[str, int], Cell]:
    """
    One result per (point, seed): the first complete trial's (lowest number); the others, drawn by
    parallel workers or re-queued, are counted as duplicates.

    :param trials: the study's trials
    :return: (point, seed) -> cell
    """
    cells: dict[tuple[str, int], Cell] = {}
    for t in sorted(trials, key=lambda t: t.number):
        if t.state != TrialState.COMPLETE or "point" not in t.params:
            continue
        key = (t.params["point"], int(t.params["seed"]))
        if key in cells:
            cells[key].duplicates += 1
        else:
            cells[key] = Cell(key[0], key[1], float(t.value), t.number, 0)  # type: ignore[arg-type]
    return cells


def parameter_table(
    cells: dict[tuple[str, int], Cell], base: dict[str, Any], params: Sequence[str]
) -> list[dict[str, Any]]:
    """
    Rows (parameter, value, default?, seeds, mean, std, per-seed values) for every parameter's grid; the
    default row of each parameter is the shared default point.
    """
    by_point: dict[str, list[Cell]] = {}
    for cell in cells.values():
        by_point.setdefault(cell.point, []).append(cell)
    rows = []
    for param in params:
        entries = [(base[param], DEFAULT_POINT)]
        entries += [(parse_point(p)[param], p) for p in by_point if p != DEFAULT_POINT and param in parse_point(p)]
        for value, point in sorted(entries, key=lambda e: e[0]):
            found = sorted(by_point.get(point, []), key=lambda c: c.seed)
            values = [c.value for c in found]
            rows.append(
                {
                    "parameter": param,
                    "value": value,
                    "default": point == DEFAULT_POINT,
                    "n_seeds": len(values),
                    "mean": float(np.mean(values)) if values else float("nan"),
                    "std": float(np.std(values)) if values else float("nan"),
                    "per_seed": ";".join(f"{c.seed}:{c.value:.4g}" for c in found),
                }
            )
    return rows


def write_table(rows: Sequence[dict[str, Any]], path: str) -> None:
    with open(path, "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(rows[0]) if rows else ["parameter"])
        writer.writeheader()
        writer.writerows(rows)


def plot_parameter(rows: Sequence[dict[str, Any]], param: str, metric_label: str, path: str) -> None:
    """The metric against the parameter's value: mean over seeds, error bars one standard deviation."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    mine = [r for r in rows if r["parameter"] == param and r["n_seeds"] > 0]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    x = [r["value"] for r in mine]
    ax.errorbar(x, [r["mean"] for r in mine], yerr=[r["std"] for r in mine], marker="o", capsize=4)
    for r in mine:
        if r["default"]:
            ax.plot(
                [r["value"]], [r["mean"]], marker="*", markersize=14, color="tab:red", label="default", linestyle="none"
            )
    if param in LOG_SCALE:
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())  # the grid's own values label the axis
    ax.set_xticks(x, [f"{v:g}" for v in x])
    ax.set_xlabel(param)
    ax.set_ylabel(metric_label)
    ax.set_title(f"{param} (mean ± std over seeds)")
    ax.grid(alpha=0.3)
    if any(r["default"] for r in mine):
        ax.legend(loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_importances(study: optuna.Study, folder: str, seed: int = 0) -> list[tuple[str, float]]:
    """fANOVA importances of the importance study: ``importance.csv`` and ``importance.png``."""
    import matplotlib.pyplot as plt

    evaluator = optuna.importance.FanovaImportanceEvaluator(seed=seed)
    importances = list(optuna.importance.get_param_importances(study, evaluator=evaluator).items())
    with open(os.path.join(folder, "importance.csv"), "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["parameter", "fanova_importance"])
        writer.writerows(importances)
    fig, ax = plt.subplots(figsize=(6, 0.4 * len(importances) + 1.2))
    names = [name for name, _ in importances][::-1]
    ax.barh(names, [value for _, value in importances][::-1])
    ax.set_xlabel("fANOVA importance (sums to 1)")
    ax.set_title(f"Parameter importances ({len(study.get_trials(states=(TrialState.COMPLETE,)))} trials)")
    fig.tight_layout()
    fig.savefig(os.path.join(folder, "importance.png"), dpi=100)
    plt.close(fig)
    return importances


def write_report(
    folder: str,
    rows: Sequence[dict[str, Any]],
    params: Sequence[str],
    settings: dict[str, Any],
    cells: dict[tuple[str, int], Cell],
    counts: dict[str, int],
    missing: list[tuple[str, int]],
    importances: list[tuple[str, float]] | None,
    importance_trials: int,
) -> str:
    """The markdown report of the sensitivity study (budget, one table and figure per parameter, importances)."""
    metric = settings["metric"]
    label = "mean evaluation reward" if metric == "reward" else "MCR (%)"
    duplicates = sum(c.duplicates for c in cells.values())
    env_kwargs = settings.get("env_kwargs")
    lines = [
        f"# Sensitivity of {settings['algo']} on {settings['env']}",
        "",
        f"Budget: {settings['n_timesteps']} environment steps per run, seeds {settings['seeds']}, "
        f"{len(settings['points'])} grid points ({len(settings['points']) * len(settings['seeds'])} runs); "
        f"metric: {label} over {settings['n_eval_episodes']} evaluation episodes at the end of training. "
        "Other settings: the YAML's defaults" + (f", env kwargs {env_kwargs}" if env_kwargs else "") + ".",
        "",
        f"Trials: {', '.join(f'{n} {s}' for s, n in sorted(counts.items()))}; {len(cells)} grid cells done, "
        f"{duplicates} duplicate trial(s) merged, {len(missing)} cell(s) missing.",
        "",
        "Each parameter moves alone; the starred point is the default, shared by every curve. Error bars: one "
        "standard deviation over seeds.",
        "",
    ]
    for param in params:
        mine = [r for r in rows if r["parameter"] == param]
        lines += [f"## {param}", "", f"| {param} | seeds | {label} (mean ± std) | per seed |"]
        lines += ["| --- | --- | --- | --- |"]
        for r in mine:
            value = f"**{r['value']}** (default)" if r["default"] else f"{r['value']}"
            stat = f"{r['mean']:.4g} ± {r['std']:.3g}" if r["n_seeds"] else "not run"
            lines.append(f"| {value} | {r['n_seeds']} | {stat} | {r['per_seed']} |")
        lines += ["", f"![{param}]({param}.png)", ""]
    lines += ["## Parameter importances (fANOVA)", ""]
    if importances:
        lines += [
            f"From a separate study of {importance_trials} trials sampling all parameters at once over the grids' "
            "ranges (one seed each): one-at-a-time data cannot rank parameters. With this few trials the ranking "
            "is a rough guide.",
            "",
            "| parameter | importance |",
            "| --- | --- |",
        ]
        lines += [f"| {name} | {value:.3f} |" for name, value in importances]
        lines += ["", "![importance](importance.png)", ""]
    else:
        lines += ["Not computed (run with `--importance-trials N`, N >= 2).", ""]
    lines += ["Reproduce: `" + settings.get("command", "") + "`", ""]
    path = os.path.join(folder, "report.md")
    with open(path, "w") as file:
        file.write("\n".join(lines))
    return path
