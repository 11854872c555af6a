"""Rows of a results table from collected runs: per run its validation MCR curve and each 100-seed summary, with a
95 % Wilson interval on MCR; then per algorithm the pooled rate over its runs (episodes treated as independent).

    python results/learning_v1/scripts/warm_table.py results/learning_v1/warm_start_query_alpha1/*_seed*
"""

import csv
import json
import math
import sys
from collections import defaultdict
from pathlib import Path


def wilson(successes: float, n: float, z: float = 1.96) -> tuple[float, float]:
    centre = (successes + z * z / 2) / (n + z * z)
    half = z * math.sqrt(successes * (n - successes) / n + z * z / 4) / (n + z * z)
    return 100 * (centre - half), 100 * (centre + half)


pooled: dict[tuple[str, str], list[float]] = defaultdict(lambda: [0.0, 0.0])
for run in map(Path, sys.argv[1:]):
    curve = [f"{float(row['MCR']):.0f}" for row in csv.DictReader((run / "eval_metrics.csv").open())]
    print(f"{run.name}: validation MCR % per evaluation: {' '.join(curve)}")
    for summary_file in sorted(run.glob("*.eval_summary.json")):
        summary = json.loads(summary_file.read_text())
        agg, name = summary["aggregate"], summary_file.name.removesuffix(".eval_summary.json")
        low, high = wilson(agg["n_success"], agg["n_episodes"])
        paired = summary.get("paired") or {}
        dft = f"{paired['dFT']:+.1f} (n={paired['n_common']:.0f})" if "dFT" in paired else "-"
        ends = ", ".join(f"{k[4:]} {agg[k]:.0f}" for k in ("end_success", "end_building", "end_uav", "end_wall",
                                                            "end_floor", "end_ceiling", "end_timeout") if agg.get(k))
        failed = ", ".join(f"{k[7:]} {v:.0f}" for k, v in agg.items() if k.startswith("failed_") and v)
        print(f"  {name}: MCR {agg['MCR']:.0f} [{low:.0f}, {high:.0f}], OAR {agg['OAR']:.0f}, BVR {agg['BVR']:.0f}, "
              f"FKR {agg['FKR']:.1f}, FT {agg['FT']:.0f}, dFT {dft}, ends: {ends}; failed: {failed or '-'}")
        key = (run.name.split("_seed")[0], name.split("_")[0])
        pooled[key][0] += agg["n_success"]
        pooled[key][1] += agg["n_episodes"]
for (algo, kind), (successes, n) in sorted(pooled.items()):
    low, high = wilson(successes, n)
    rate = 100 * successes / n
    print(f"pooled {algo} {kind}: {successes:.0f}/{n:.0f} = {rate:.1f} %, Wilson 95 % [{low:.1f}, {high:.1f}]")
