#!/bin/bash
# Reads each confirmation run once on dev as soon as it has finished (results/formation_v3/scripts/confirm_read.sh).
W=/work/wt-pilots2/logs_c
jobs=("pemaddpg $W/pemaddpg/urban_inspection_v3_1 1 1" "maddpg $W/maddpg/urban_inspection_v3_2 5 2"
      "pemaddpg $W/pemaddpg/urban_inspection_v3_2 2 2" "maddpg $W/maddpg/urban_inspection_v3_3 6 3"
      "pemaddpg $W/pemaddpg/urban_inspection_v3_3 3 3")
while true; do
  left=0
  for j in "${jobs[@]}"; do
    set -- $j
    dest=/work/main/results/formation_v3/pilots/C$3_v3B_$1_seed$4
    [ -e $dest/read.log ] && continue
    left=1
    if [ -f $2/training_complete.json ]; then
      echo "$(date -u +%FT%T) read C$3 $2" >> /work/pilot_logs/confirm_chain.log
      bash /work/main/results/formation_v3/scripts/confirm_read.sh $1 $2 $3 $4 >> /work/pilot_logs/read_watcher.log 2>&1
      echo "$(date -u +%FT%T) read C$3 rc $?" >> /work/pilot_logs/confirm_chain.log
    fi
  done
  [ $left = 0 ] && exit 0
  sleep 60
done
