"""The formation pilots' validation curves: MCR and FKR against training steps, one panel per algorithm.

Reads every ``pilots/<name>/eval_metrics.csv`` (20 validation seeds every 10 000 steps, written during training)
and, for scale, the v2 runs of the same training seed 0 (``results/learning_v1/pilot_closing``). Curves only: the
pilots' reads are the dev evaluations in their ``read.log``.

    python results/formation_v3/scripts/pilot_curves.py     # writes results/formation_v3/fig_pilot_curves.png
"""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from task_rule import FKR_BAR

HERE = Path(__file__).resolve().parents[1]
V2_RUNS = HERE.parent / "learning_v1" / "pilot_closing"
#: pilot folder -> its legend label (the RUNS.md names).
PILOTS = {
    "pemaddpg": {
        "P1_v3_pemaddpg_seed0": "P1 v3 defaults",
        "P3_v3s01_pemaddpg_seed0": "P3 shared weight 0.1",
        "P5_v3lead_pemaddpg_seed0": "P5 leader pays c=1",
        "P7b_v3lead3obs_pemaddpg_seed0": "P7b c=3 + error obs",
    },
    "maddpg": {
        "P2_v3_maddpg_seed0": "P2 v3 defaults",
        "P4_v3s01_maddpg_seed0": "P4 shared weight 0.1",
        "P6_v3lead_maddpg_seed0": "P6 leader pays c=1",
        "P8_v3lead3obs_maddpg_seed0": "P8 c=3 + error obs",
    },
}
#: The v2 run of seed 0, in the folders it was written to (MADDPG's to 100 000 steps, then resumed to 150 000).
V2_REFERENCE = {"pemaddpg": ["pemaddpg_seed0"], "maddpg": ["maddpg_seed0", "maddpg_seed0_to_150k"]}


def read_curve(*paths: Path) -> tuple[list[int], list[float], list[float]]:
    """Steps, MCR and FKR of ``eval_metrics.csv`` files, one after the other (a run and its resumed part)."""
    rows: list[dict[str, str]] = []
    for path in paths:
        with path.open() as f:
            rows += [r for r in csv.DictReader(f) if not rows or float(r["timesteps"]) > float(rows[-1]["timesteps"])]
    return [int(float(r["timesteps"])) for r in rows], [float(r["MCR"]) for r in rows], [float(r["FKR"]) for r in rows]


def main() -> None:
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for column, (algo, pilots) in enumerate(PILOTS.items()):
        curves = {label: [HERE / "pilots" / name / "eval_metrics.csv"] for name, label in pilots.items()}
        curves["v2 (same seed 0)"] = [V2_RUNS / run / "eval_metrics.csv" for run in V2_REFERENCE[algo]]
        for label, paths in curves.items():
            steps, mcr, fkr = read_curve(*paths)
            style = {"color": "black", "linestyle": "--"} if label.startswith("v2") else {}
            axes[0, column].plot(steps, mcr, marker=".", label=label, **style)
            axes[1, column].plot(steps, fkr, marker=".", label=label, **style)
        label_column(axes, column, {"pemaddpg": "PE-MADDPG", "maddpg": "MADDPG"}[algo] + ", training seed 0")
    save(fig, "fig_pilot_curves.png")


def label_column(axes, column: int, title: str) -> None:
    """Title, axis labels, the milestone line and the legends of one algorithm's MCR (top) and FKR (bottom) panels."""
    axes[0, column].set_title(title)
    axes[0, column].set_ylabel("MCR (%), 20 validation seeds")
    axes[1, column].set_ylabel("FKR (%), 20 validation seeds")
    axes[1, column].axhline(FKR_BAR, color="grey", linewidth=0.8, linestyle=":", label="milestone 20 %")
    axes[1, column].set_xlabel("environment steps")
    axes[0, column].legend(fontsize=8)
    axes[1, column].legend(fontsize=8)


def save(fig, name: str) -> None:
    fig.tight_layout()
    out = HERE / name
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
