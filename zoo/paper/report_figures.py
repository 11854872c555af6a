"""The figures of a comparison study: training curves, learning curves (MCR against environment steps) and
scalability, as PNG files (matplotlib, Agg backend). rl_zoo3's ``plots`` draw one reward curve per run from
Monitor files; these are means over seeds of the paper's metrics.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from study_results import (
    COLORS,
    WINDOW,
    RunResult,
    Study,
    aligned_curves,
    display_name,
    mean_std,
    read_learning_curve,
)


def _plot_curves(ax, groups: Mapping[str, Sequence[RunResult]], ablation: bool) -> None:
    for algo, runs in groups.items():
        curves = aligned_curves(runs)
        if curves.size == 0:
            continue
        episodes = np.arange(1, curves.shape[1] + 1)
        mean = curves.mean(axis=0)
        label = f"{display_name(algo, ablation)} ({curves.shape[0]} seeds)"
        (line,) = ax.plot(episodes, mean, color=COLORS.get(algo), label=label)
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

    # wrapped to the figure's width (about 11 characters per inch at the default size), so no title is clipped
    fig.suptitle(textwrap.fill(title, width=int(11 * fig.get_figwidth())))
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
        color = COLORS.get(label)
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
                ax.errorbar(ns, mean, yerr=std, marker="o", capsize=3, color=COLORS.get(algo), label=display_name(algo))
        ax.set_xlabel("Followers")
        ax.set_ylabel(label)
        ax.set_xticks(ns)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    b = study.budget
    _save_figure(fig, path, f"Scalability, budget: {b.n_timesteps:,} steps per run, seeds {list(b.scalability_seeds)}")
