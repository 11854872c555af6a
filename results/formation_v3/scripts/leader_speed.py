"""FKR against the leader's speed, over every pilot and confirmation run read on dev (issue 31, point 3).

Each run's final model on the 100 dev seeds (``pilots/<name>/eval_episodes.csv``). The leader's mean speed of an
episode is FD / (FT dt) (FD: its path in m, FT: steps, dt: the env's step in s). Writes:

- ``fig_leader_speed.png``: one dot per episode (leader speed, FKR), one circle per run (its means);
- ``t4_leader_speed.csv``: per run, the episode-mean FKR (the metric) and the step-weighted one (each step of every
  episode counts once), and the FKR, episode count and end causes of the episodes in each leader-speed bin.

    python results/formation_v3/scripts/leader_speed.py
"""

from __future__ import annotations

import csv
from collections import Counter

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from pilot_curves import HERE

from urban_uav.config import EnvConfig

DT = EnvConfig().dt  # every pilot and confirmation run kept the default step
#: Leader-speed bins in m/s (v_max is 18).
BINS = ((0.0, 6.0), (6.0, 10.0), (10.0, 14.0), (14.0, 18.5))


def main() -> None:
    rows, fig = [], plt.figure(figsize=(8, 5.5))
    for folder in sorted((HERE / "pilots").iterdir()):
        episodes_file = folder / "eval_episodes.csv"
        if not episodes_file.exists():
            continue
        with episodes_file.open() as f:
            episodes = list(csv.DictReader(f))
        length = np.array([float(e["FT"]) for e in episodes])
        speed = np.array([float(e["FD"]) for e in episodes]) / (length * DT)
        fkr = 100 * np.array([float(e["FKR"]) for e in episodes])
        algo = "maddpg" if "_maddpg_" in folder.name else "pemaddpg"
        name = folder.name.split("_")[0]
        row: dict[str, object] = {
            "run": name,
            "algo": algo,
            "episodes": len(episodes),
            "leader_speed": round(float(speed.mean()), 1),
            "FKR": round(float(fkr.mean()), 1),
            "FKR_step_weighted": round(float((fkr * length).sum() / length.sum()), 1),
        }
        for low, high in BINS:
            inside = (speed >= low) & (speed < high)
            causes = Counter(e["end_cause"] for e, i in zip(episodes, inside, strict=True) if i)
            row[f"episodes_{low:g}-{high:g}"] = int(inside.sum())
            row[f"FKR_{low:g}-{high:g}"] = round(float(fkr[inside].mean()), 1) if inside.any() else ""
            row[f"ends_{low:g}-{high:g}"] = " ".join(f"{c} {n}" for c, n in causes.most_common())
        rows.append(row)
        color = "tab:blue" if algo == "pemaddpg" else "tab:orange"
        plt.scatter(speed, fkr, s=4, alpha=0.25, color=color)
        plt.scatter([speed.mean()], [fkr.mean()], s=60, color=color, edgecolor="black", zorder=3)
        plt.annotate(name, (speed.mean(), fkr.mean()), textcoords="offset points", xytext=(5, 4), fontsize=8)
    plt.scatter([], [], color="tab:blue", label="PE-MADDPG (dots: episodes, circles: run means)")
    plt.scatter([], [], color="tab:orange", label="MADDPG")
    plt.axhline(20, color="grey", linewidth=0.8, linestyle=":", label="milestone 20 %")
    plt.xlabel("leader's mean speed in the episode, FD / (FT dt) (m/s)")
    plt.ylabel("FKR of the episode (%)")
    plt.title("Formation keeping against the leader's speed (final models, 100 dev seeds each)", fontsize=10)
    plt.legend(fontsize=8)
    plt.tight_layout()
    out = HERE / "fig_leader_speed.png"
    plt.savefig(out, dpi=110)
    with (HERE / "t4_leader_speed.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    for r in rows:
        print(r)
    print(f"wrote {out} and {HERE / 't4_leader_speed.csv'}")


if __name__ == "__main__":
    main()
