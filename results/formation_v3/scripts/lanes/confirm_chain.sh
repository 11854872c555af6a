#!/bin/bash
# The 3 + 3 confirmation of P7b/P8's setting (issue 31), two at a time, in /work/wt-pilots2 (commit 27d62f7).
# usage: confirm_chain.sh <algo> <seed> [<algo> <seed> ...]: runs them one after the other (one lane).
cd /work/wt-pilots2
export PYTHONPATH=$PWD:$PWD/envs:$PWD/zoo
while [ $# -gt 1 ]; do
  algo=$1; seed=$2; shift 2
  echo "$(date -u +%FT%T) start $algo seed $seed" >> /work/pilot_logs/confirm_chain.log
  /work/venv/bin/python zoo/train.py --algo $algo --env urban_inspection_v3 -n 150000 --seed $seed --eval-freq 10000 --eval-episodes 20 --num-threads 1 -f logs_c --env-kwargs leader_formation_weight:3.0 leader_velocity_term:False formation_error_observation:True "reward_weights:{'failure_penalty': 130.0}" > /work/pilot_logs/C_${algo}_seed${seed}.log 2>&1 < /dev/null
  echo "$(date -u +%FT%T) end $algo seed $seed rc $?" >> /work/pilot_logs/confirm_chain.log
done
