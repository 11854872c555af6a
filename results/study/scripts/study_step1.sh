#!/bin/bash
# PROTOCOL.md section 7, step 1 (train every arm x seed, read the dev seeds), from the worktree at CODE_COMMIT.
# Rerun the same script to resume after a stop: compare.py resumes every run from its last checkpoint.
# usage: study_step1.sh <ENV arguments of PROTOCOL.md section 2's outcome, e.g. --env urban_inspection_v2>
cd /work/wt-study
export PYTHONPATH=$PWD:$PWD/envs:$PWD/zoo
echo "$(date -u +%FT%T) start step 1 at $(git rev-parse HEAD): $*" >> /work/study_logs/study.log
/work/venv/bin/python zoo/paper/compare.py "$@" --ablation --scripted --seeds 100 101 102 103 104 \
    -n 150000 --n-jobs 2 --num-threads 1 --train-eval-freq 10000 --train-eval-episodes 20 --eval-episodes 100 \
    --output-dir logs/study >> /work/study_logs/compare_step1.log 2>&1 < /dev/null
echo "$(date -u +%FT%T) end step 1 rc $?" >> /work/study_logs/study.log
