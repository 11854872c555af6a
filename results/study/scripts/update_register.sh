#!/bin/bash
# Replace the rows of results/study/RUNS.md's register table with register.py's, collect finished runs, commit.
set -euo pipefail
cd /work/main
PYTHON=/work/venv/bin/python bash results/study/collect.sh /work/wt-study/logs/study
head -n "$(grep -n '^|---|---|---|---|---|---|---|---|$' results/study/RUNS.md | cut -d: -f1)" results/study/RUNS.md > /tmp/RUNS.head
{ cat /tmp/RUNS.head; /work/venv/bin/python results/study/register.py /work/wt-study/logs/study; } > results/study/RUNS.md
git add results/study
git commit -qm "results/study: ${1:-register and finished runs} ($(date -u +%H:%M))" && echo committed
