"""The confirmation's validation curves (C1-C6, setting B): MCR and FKR against training steps, per algorithm.

Each algorithm's three confirmation seeds (``pilots/C<k>_v3B_<algo>_seed<s>/eval_metrics.csv``, 20 validation
seeds every 10 000 steps), beside the pilot of seed 0 that chose the setting (P7b, P8; dashed). Curves only: the
task rule reads the final models on dev (``task_rule.py``). Runs not read yet are left out and named.

    python results/formation_v3/scripts/confirmation_curves.py  # writes fig_confirmation_curves.png
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from pilot_curves import HERE, label_column, read_curve, save
from task_rule import CONFIRMATION

SEED0_PILOT = {"pemaddpg": "P7b_v3lead3obs_pemaddpg_seed0", "maddpg": "P8_v3lead3obs_maddpg_seed0"}
TITLES = {"pemaddpg": "PE-MADDPG", "maddpg": "MADDPG"}


def main() -> None:
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for column, algo in enumerate(SEED0_PILOT):
        curves: dict[str, tuple[Path, dict]] = {
            f"{SEED0_PILOT[algo].split('_')[0]} seed 0 (chose the setting)": (
                HERE / "pilots" / SEED0_PILOT[algo] / "eval_metrics.csv",
                {"color": "black", "linestyle": "--"},
            )
        }
        for k, run_algo, seed in CONFIRMATION:
            if run_algo == algo:
                curves[f"C{k} seed {seed}"] = (HERE / "pilots" / f"C{k}_v3B_{algo}_seed{seed}" / "eval_metrics.csv", {})
        for label, (path, style) in curves.items():
            if not path.exists():
                print(f"{label}: not read yet, left out")
                continue
            steps, mcr, fkr = read_curve(path)
            axes[0, column].plot(steps, mcr, marker=".", label=label, **style)
            axes[1, column].plot(steps, fkr, marker=".", label=label, **style)
        label_column(axes, column, f"{TITLES[algo]}, setting B")
    save(fig, "fig_confirmation_curves.png")


if __name__ == "__main__":
    main()
