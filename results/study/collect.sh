#!/bin/bash
# Commits-ready copy of every finished study run (results/PROTOCOL.md section 7): its logs and its final model's
# policy file into results/study/runs/<algo>/seed_<seed>/, never the 10 MB model zip. Runs already collected are
# refreshed (a later eval_<split>/ read is added); unfinished runs are listed and left.
# usage: results/study/collect.sh <the study's --output-dir, e.g. /work/wt-study/logs/study>
set -euo pipefail
study=$(realpath "$1")
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
python=${PYTHON:-python}
for seed_dir in "$study"/runs/base/*/seed_*; do
  algo=$(basename "$(dirname "$seed_dir")"); seed=$(basename "$seed_dir")
  run=$(find "$seed_dir/$algo" -mindepth 1 -maxdepth 1 -type d 2>/dev/null | sort -V | tail -1)  # rl-zoo numbering: _10 after _9
  if [ -z "$run" ] || [ ! -f "$run/training_complete.json" ]; then
    echo "not finished: $algo $seed"; continue
  fi
  dest="$here/runs/$algo/$seed"
  mkdir -p "$dest"
  # test_split_uses.jsonl: the log of every read of the test seeds (PROTOCOL.md section 5), once it exists
  for f in config.yml episodes.csv eval_metrics.csv evaluations.npz training_complete.json 0.monitor.csv \
      test_split_uses.jsonl; do
    [ -f "$run/$f" ] && cp "$run/$f" "$dest/"
  done
  cp "$seed_dir"/*.log "$seed_dir/compare_budget.json" "$dest/" 2>/dev/null || true
  for e in "$seed_dir"/eval*/; do [ -d "$e" ] && cp -r "$e" "$dest/"; done
  if [ ! -f "$dest/$algo.policy.zip" ]; then
    "$python" "$repo/zoo/export_policy.py" --algo "$algo" --run-dir "$run" -o "$dest/$algo.policy.zip" > /dev/null
  fi
  echo "collected: $algo $seed -> ${dest#$repo/}"
done
if [ -d "$study/runs/base/scripted" ]; then
  mkdir -p "$here/runs/scripted"
  for e in "$study"/runs/base/scripted/eval*/; do [ -d "$e" ] && cp -r "$e" "$here/runs/scripted/"; done
fi
