"""Copy one trained run's small files into results/: config, learning curve, training episodes and its evaluations
(each eval_metrics.json split into <name>.eval_summary.json without the episodes, and <name>.eval_episodes.csv).

    python results/learning_v1/scripts/collect_run.py LOG_FOLDER DEST NAME=EVAL_DIR [NAME=EVAL_DIR ...]

LOG_FOLDER is train.py's -f folder of the run (it holds <algo>/<env>_<k>/); e.g.
    collect_run.py logs/study_speed/runs/base/maddpg/seed_0 results/learning_v1/study_speed/maddpg_seed0 \
        final_100k=eval_final_paired selected_MCR_60k=eval_select_MCR
"""

import json
import shutil
import sys
from pathlib import Path

log_folder, dest = Path(sys.argv[1]), Path(sys.argv[2])
(run_dir,) = [p.parent for p in log_folder.glob("*/*/config.yml")]
dest.mkdir(parents=True, exist_ok=True)
for name in ("config.yml", "eval_metrics.csv", "episodes.csv"):
    shutil.copy(run_dir / name, dest / name)
for item in sys.argv[3:]:
    name, eval_dir = item.split("=", 1)
    result = json.loads((log_folder / eval_dir / "eval_metrics.json").read_text())
    result.pop("episodes", None)
    (dest / f"{name}.eval_summary.json").write_text(json.dumps(result, indent=1, default=str) + "\n")
    shutil.copy(log_folder / eval_dir / "eval_episodes.csv", dest / f"{name}.eval_episodes.csv")
    agg = result["aggregate"]
    print(f"{dest.name} {name}: MCR {agg['MCR']:.0f}, OAR {agg['OAR']:.0f}, BVR {agg['BVR']:.0f}, FKR {agg['FKR']:.1f}")
