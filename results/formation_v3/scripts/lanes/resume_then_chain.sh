#!/bin/bash
# Resume one confirmation run from its last checkpoint, then run the rest of its lane with confirm_chain.sh.
# usage: resume_then_chain.sh <algo> <run-folder under logs_c/<algo>/> [<algo> <seed> ...]
cd /work/wt-pilots2
export PYTHONPATH=$PWD:$PWD/envs:$PWD/zoo
algo=$1; run=$2; shift 2
echo "$(date -u +%FT%T) resume $algo $run" >> /work/pilot_logs/confirm_chain.log
/work/venv/bin/python zoo/train.py --algo $algo --env urban_inspection_v3 --resume logs_c/$algo/$run -f logs_c --num-threads 1 > /work/pilot_logs/C_${algo}_${run}_resume.log 2>&1 < /dev/null
echo "$(date -u +%FT%T) end resume $algo $run rc $?" >> /work/pilot_logs/confirm_chain.log
[ $# -gt 1 ] && exec bash /work/pilot_logs/confirm_chain.sh "$@"
