"""Benchmark: the README's Python API against ``zoo/train.py``, env steps per second on the same task.

Each round runs, one after the other as fresh processes (so that both see the same machine load):

- ``api``: the README's snippet, ``PEMADDPG(urban_inspection_v0.parallel_env()).learn(N)``, as a user writes
  it (no thread setting: ``learn()`` picks one thread itself);
- ``zoo``: ``zoo/train.py --algo pemaddpg --env urban_inspection_v0 -n N`` (its YAML entry for v0 holds the
  library's defaults), with the periodic evaluations and checkpoints off;
- ``api-all-threads``: the snippet with ``num_threads`` = the machine's cores, what ``learn()`` ran with
  before it set one thread (torch's default).

Steps/s is N over the wall time of ``learn()`` (the zoo's ``training_complete.json``), so imports and set-up
are left out of both. Prints every round, the median of each variant, the ratios and the load average.

    python zoo/benchmarks/bench_api_vs_zoo.py                     # 2 rounds of 1 500 steps
    python zoo/benchmarks/bench_api_vs_zoo.py --steps 3000 --rounds 3
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile

ZOO_TRAIN = pathlib.Path(__file__).resolve().parents[1] / "train.py"

#: The README's snippet, timed around ``learn()`` only; ``{threads}`` is empty or ``, num_threads=K``.
API_SNIPPET = """
import time
from sb3_pemaddpg import PEMADDPG
from urban_uav import urban_inspection_v0

env = urban_inspection_v0.parallel_env()
model = PEMADDPG(env, seed={seed}{threads})
start = time.perf_counter()
model.learn({steps})
print({steps} / (time.perf_counter() - start))
"""


def api_steps_per_second(steps: int, seed: int, num_threads: int | None) -> float:
    threads = "" if num_threads is None else f", num_threads={num_threads}"
    code = API_SNIPPET.format(steps=steps, seed=seed, threads=threads)
    output = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return float(output.split()[-1])


def zoo_steps_per_second(steps: int, seed: int) -> float:
    with tempfile.TemporaryDirectory() as folder:
        command = [sys.executable, str(ZOO_TRAIN), "--algo", "pemaddpg", "--env", "urban_inspection_v0"]
        command += ["-n", str(steps), "--seed", str(seed), "-f", folder]
        command += ["--eval-freq", "0", "--eval-episodes", "1", "--checkpoint-freq", "0"]
        subprocess.run(command, capture_output=True, text=True, check=True)
        (record,) = pathlib.Path(folder).glob("pemaddpg/*/training_complete.json")
        return float(json.loads(record.read_text())["steps_per_second"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=1500, help="env steps per run (updates start at 128)")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    print(f"{args.rounds} rounds of {args.steps} steps; {cores} cores; load average {os.getloadavg()}", flush=True)
    runs: dict[str, list[float]] = {"api": [], "zoo": [], "api-all-threads": []}
    for round_ in range(args.rounds):
        runs["api"].append(api_steps_per_second(args.steps, args.seed, None))
        runs["zoo"].append(zoo_steps_per_second(args.steps, args.seed))
        runs["api-all-threads"].append(api_steps_per_second(args.steps, args.seed, cores))
        row = "  ".join(f"{name} {values[-1]:6.1f}" for name, values in runs.items())
        print(f"round {round_}: steps/s  {row}  load {os.getloadavg()[0]:.2f}", flush=True)
    median = {name: statistics.median(values) for name, values in runs.items()}
    print("median steps/s: " + ", ".join(f"{name} {value:.1f}" for name, value in median.items()))
    print(
        f"api / zoo {median['api'] / median['zoo']:.3f}; "
        f"api / api-all-threads {median['api'] / median['api-all-threads']:.2f}; "
        f"load average after {os.getloadavg()}"
    )


if __name__ == "__main__":
    main()
