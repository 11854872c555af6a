#!/bin/bash
# The one dev read of a finished confirmation run (issue 31, results/PROTOCOL.md section 2), as the pilots were read.
# usage: confirm_read.sh <algo> <run dir> <C-number> <seed>
# writes results/formation_v3/pilots/C<k>_v3B_<algo>_seed<seed>/ (read.log, followers.json and the run's logs)
set -euo pipefail
algo=$1; run=$2; k=$3; seed=$4
cd /work/main
source /work/venv/bin/activate
export MPLBACKEND=Agg OMP_NUM_THREADS=1
dest=results/formation_v3/pilots/C${k}_v3B_${algo}_seed${seed}
test -f "$run/training_complete.json" || { echo "$run has not finished training" >&2; exit 1; }
grep -qx "seed: $seed" "$run/config.yml" || { echo "$run did not train seed $seed" >&2; exit 1; }
test ! -e "$dest/read.log" || { echo "$dest/read.log exists: each final model is read once" >&2; exit 1; }
mkdir -p "$dest"
uptime > "$dest/read.log"
python zoo/evaluate.py --algo "$algo" --run-dir "$run" --split dev -n 100 --num-threads 1 >> "$dest/read.log" 2>&1
python results/formation_v3/scripts/pilot_read.py --algo "$algo" --run-dir "$run" --out "$dest/followers.json" >> "$dest/read.log" 2>&1
uptime >> "$dest/read.log"
for f in config.yml episodes.csv eval_metrics.csv evaluations.npz training_complete.json eval_episodes.csv eval_metrics.json; do
  cp "$run/$f" "$dest/"
done
echo done >> "$dest/read.log"
