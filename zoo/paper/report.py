"""The markdown report of a comparison study (paper sections 5.1, 5.3, 5.4, 5.6): :func:`write_report` turns a
``study_results.Study`` into markdown, CSV, JSON and PNG files (tables:
``report_tables.py``, figures: ``report_figures.py``). ``compare.py`` decides
which runs exist and where; this module never trains anything. rl_zoo3's ``plots`` draw reward curves from
Monitor files; the paper's tables of six metrics over seeds are this project's own.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path

import report_tables
from pemaddpg_zoo.evaluate import json_safe
from report_figures import plot_learning_curves, plot_scalability, plot_training_curves
from study_results import CONVERGENCE_TOLERANCE, WINDOW, Study, read_learning_curve


def _write(path: Path, text: str) -> None:
    path.write_text(text)


def _write_csv(path: Path, records: Sequence[Mapping]) -> None:
    keys = list(dict.fromkeys(k for r in records for k in r))
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(records)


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
    summary: dict = {"budget": asdict(study.budget), "missing_runs": study.missing}
    sections: list[tuple[str, str, str]] = []  # (title, file name, body)

    def emit(name: str, title: str, intro: str, table: str, records: list[dict]) -> None:
        body = f"{intro}\n\n{budget}\n\n{table}"
        _write(out_dir / f"{name}.md", f"# {title}\n\n{body}")
        _write_csv(out_dir / f"{name}.csv", records)
        written.extend([out_dir / f"{name}.md", out_dir / f"{name}.csv"])
        summary[name] = records
        sections.append((title, f"{name}.md", body))

    table, records = report_tables.metrics_table(study.main)
    emit(
        "comparison",
        "Performance comparison of different algorithms (paper section 5.3)",
        report_tables.METRIC_NOTE,
        table,
        records,
    )
    if study.ablation:
        table, records = report_tables.metrics_table(study.ablation, ablation=True)
        intro = report_tables.METRIC_NOTE + (
            ' The paper\'s "MADDPG-Entropy" row is left out: the paper never defines it.'
        )
        emit("ablation", "Ablation experiment (paper section 5.6)", intro, table, records)

    with_episodes = {a: runs for a, runs in study.main.items() if any(r.episodes for r in runs)}
    if with_episodes:
        table, records = report_tables.end_causes_table(with_episodes)
        intro = (
            "How the evaluation episodes ended, all seeds together: success, collision (with a building or another "
            "UAV), out of bounds (through the floor, the ceiling or a side wall), timeout. OAR counts both "
            "collisions and airspace exits as failures; BVR is the share of episodes ended by an airspace exit "
            "(mean ± std over seeds)."
        )
        emit("end_causes", "End causes of the evaluation episodes", intro, table, records)
    reference = next((r for r in study.main.get("scripted", []) if r.episodes), None)
    if reference is not None and len(with_episodes) > 1:
        table, records = report_tables.paired_table(with_episodes, reference)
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
        table, records = report_tables.training_table(trained)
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
        plot_learning_curves(
            out_dir / "learning_curves.png",
            {a: r for a, r in trained_runs.items() if r},
            title=f"MCR of the evaluations during training, budget {b.n_timesteps:,} steps, "
            f"seeds {list(b.seeds)} (thin: one seed)",
        )
        written.append(out_dir / "learning_curves.png")
        sections.append(
            (
                "Learning curves",
                "learning_curves.png",
                (
                    "MCR of the deterministic evaluations during training (`train.py --eval-freq`, one episode per "
                    "validation seed, disjoint from the final evaluation's seeds) against environment steps."
                ),
            )
        )

    if study.scalability:
        table, records = report_tables.scalability_table(study.scalability)
        intro = (
            report_tables.METRIC_NOTE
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
    figures = {
        "training.md": "training_curves.png",
        "scalability.md": "scalability.png",
        "learning_curves.png": "learning_curves.png",
    }
    for title, name, body in sections:
        lines += [f"## {title}", "", body.replace(budget + "\n\n", ""), ""]
        if name in figures:
            lines += [f"![{title}]({figures[name]})", ""]
    _write(out_dir / "report.md", "\n".join(lines))
    written.append(out_dir / "report.md")
    return written


def main(argv: Sequence[str] | None = None) -> Path:
    """``python zoo/paper/report.py -o curves.png PE-MADDPG=logs/pemaddpg/urban_inspection_v1_1,logs/... MADDPG=...``:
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


if __name__ == "__main__":
    main()
