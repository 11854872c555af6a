#!/bin/bash
# The README's quick start as a new user runs it, timed: a fresh clone, a fresh virtual environment, and the
# commands copied from README.md. The second terminal's commands (the committed policy's metrics and GIF, then
# its ONNX export and flight) run as soon as the first command's training has started, as the README says.
#
#     bash zoo/benchmarks/quickstart_walkthrough.sh [REPO (default: this clone)] [WORKDIR (default: a temp dir)]
#
# Prints the seconds from the clone to each milestone and the load average; the commands' output goes to
# WORKDIR/cmd{1,2,3}.log.
set -u
repo=${1:-$(cd "$(dirname "$0")/../.." && pwd)}
work=${2:-$(mktemp -d -t quickstart_walkthrough.XXXXXX)}
start=$(date +%s.%N)
t() { echo "[$(python3 -c "print(f'{$(date +%s.%N) - $start:.1f}')") s] $*"; }
t "load: $(uptime)"
git clone -q "$repo" "$work/sb3-pemaddpg" && cd "$work/sb3-pemaddpg" || exit 1
t "cloned $(git rev-parse --short HEAD) into $work/sb3-pemaddpg"
python3.11 -m venv "$work/venv" && source "$work/venv/bin/activate" || exit 1
t "virtual environment made"
train=$(grep -m1 '^pip install torch==2.13.0 .* python zoo/train.py' README.md)
metrics=$(grep -m1 '^python zoo/evaluate.py --model ' README.md)
onnx=$(grep -m1 '^pip install -e ".\[deploy\]" && python zoo/export.py' README.md)
printf 'first terminal: %s\nsecond terminal: %s\nthen: %s\n' "$train" "$metrics" "$onnx"
(eval "$train") > "$work/cmd1.log" 2>&1 &
training=$!
until grep -q "Log path" "$work/cmd1.log" 2>/dev/null || ! kill -0 $training 2>/dev/null; do sleep 2; done
t "installed; the training has started"
(eval "$metrics") > "$work/cmd2.log" 2>&1
t "exit $?: the committed policy's metrics and GIF ($(ls logs/first_policy/*.gif 2>/dev/null | head -1))"
(eval "$onnx") > "$work/cmd3.log" 2>&1
t "exit $?: the committed policy exported to ONNX and flown ($(grep -m1 'episodes,' "$work/cmd3.log"))"
t "load: $(uptime)"
wait $training
t "exit $?: the training has finished"
