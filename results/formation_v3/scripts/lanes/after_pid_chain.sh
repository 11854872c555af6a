#!/bin/bash
# Waits for a running confirmation run (its pid) to end, then runs the rest of its lane with confirm_chain.sh.
# usage: after_pid_chain.sh <pid> <what it is> <algo> <seed> [<algo> <seed> ...]
pid=$1; what=$2; shift 2
while kill -0 $pid 2>/dev/null; do sleep 30; done
echo "$(date -u +%FT%T) ended (pid $pid) $what" >> /work/pilot_logs/confirm_chain.log
exec bash /work/pilot_logs/confirm_chain.sh "$@"
