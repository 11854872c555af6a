"""The task rule of ``results/PROTOCOL.md`` (section 2), applied to the six confirmation reads C1-C6 (issue 31).

B (``urban_inspection_v3`` with P7b's setting) if the six final models of both algorithms, pooled, reach a mean
FKR >= 20 % and a mean MCR >= 50 % on the 100 dev seeds; otherwise A (``urban_inspection_v2``). It refuses to
decide until all six runs have been read at their full budget on the dev split, so that the rule cannot be
applied to a part of the confirmation.

    python results/formation_v3/scripts/task_rule.py [--pilots results/formation_v3/pilots] [--out <json>]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

# (C-number, algo, training seed): the confirmation registered in results/formation_v3/RUNS.md
CONFIRMATION = [
    (1, "pemaddpg", 1),
    (2, "pemaddpg", 2),
    (3, "pemaddpg", 3),
    (4, "maddpg", 1),
    (5, "maddpg", 2),
    (6, "maddpg", 3),
]
BUDGET = 150_000
DEV_EPISODES = 100
FKR_BAR = 20.0
MCR_BAR = 50.0


def read_confirmation(pilots: Path) -> list[dict]:
    """One row per confirmation run: its dev MCR and FKR, checked to be a complete read of a finished run.

    :param pilots: the folder that holds ``C<k>_v3B_<algo>_seed<s>/``
    :return: rows with ``run``, ``algo``, ``seed``, ``MCR``, ``FKR``
    """
    rows, problems = [], []
    for k, algo, seed in CONFIRMATION:
        folder = pilots / f"C{k}_v3B_{algo}_seed{seed}"
        metrics_file, complete_file = folder / "eval_metrics.json", folder / "training_complete.json"
        if not metrics_file.exists() or not complete_file.exists():
            problems.append(f"C{k}: {folder} has no eval_metrics.json / training_complete.json (not read yet)")
            continue
        metrics = json.loads(metrics_file.read_text())
        complete = json.loads(complete_file.read_text())
        if complete["num_timesteps"] < BUDGET or complete["algo"] != algo or complete["seed"] != seed:
            problems.append(f"C{k}: trained {complete['algo']} seed {complete['seed']} for {complete['num_timesteps']}")
        if metrics["split"] != "dev" or metrics["n_episodes"] != DEV_EPISODES:
            problems.append(f"C{k}: read on {metrics['split']} x {metrics['n_episodes']}, not dev x {DEV_EPISODES}")
        aggregate = metrics["aggregate"]
        rows.append({"run": f"C{k}", "algo": algo, "seed": seed, "MCR": aggregate["MCR"], "FKR": aggregate["FKR"]})
    if problems:
        raise SystemExit("the rule needs all six confirmation reads:\n  " + "\n  ".join(problems))
    return rows


def decide(rows: list[dict]) -> dict:
    """Apply the rule to the pooled means of the six runs.

    :param rows: :func:`read_confirmation`'s rows
    :return: the pooled means, each algorithm's means (reported, not used) and the setting, "A" or "B"
    """
    pooled_fkr = sum(r["FKR"] for r in rows) / len(rows)
    pooled_mcr = sum(r["MCR"] for r in rows) / len(rows)
    per_algo = {}
    for algo in sorted({r["algo"] for r in rows}):
        own = [r for r in rows if r["algo"] == algo]
        per_algo[algo] = {key: sum(r[key] for r in own) / len(own) for key in ("MCR", "FKR")}
    setting = "B" if pooled_fkr >= FKR_BAR and pooled_mcr >= MCR_BAR else "A"
    return {"rows": rows, "pooled_FKR": pooled_fkr, "pooled_MCR": pooled_mcr, "per_algo": per_algo, "setting": setting}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pilots", type=Path, default=Path(__file__).resolve().parents[1] / "pilots")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    decision = decide(read_confirmation(args.pilots))
    for row in decision["rows"]:
        print(f"{row['run']} {row['algo']:9s} seed {row['seed']}: MCR {row['MCR']:5.1f}  FKR {row['FKR']:5.1f}")
    print(f"pooled over the six: MCR {decision['pooled_MCR']:.1f} (bar {MCR_BAR}), FKR {decision['pooled_FKR']:.1f} (bar {FKR_BAR})")
    print(f"setting {decision['setting']}: " + ("urban_inspection_v3 with P7b's setting" if decision["setting"] == "B" else "urban_inspection_v2 defaults"))
    if args.out:
        args.out.write_text(json.dumps(decision, indent=2) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    sys.exit(main())
