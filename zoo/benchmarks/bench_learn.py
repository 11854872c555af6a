"""Benchmark: what a user sees in a long training: env steps per second and resident memory.

Trains PE-MADDPG or MADDPG with the package's defaults (one torch thread) and prints, every
``--report-every`` steps, the env steps/s of the last window (wall and CPU), the resident memory (RSS), the
bytes of replay buffer filled so far and RSS minus those bytes; at the end, the steps/s over the measured
window (default steps 1 500-5 000, after the warm-up and the first updates) and the load average.

    python zoo/benchmarks/bench_learn.py                                   # PE-MADDPG, urban task v0, steps 1500-5000
    python zoo/benchmarks/bench_learn.py --algo maddpg --precision bf16 --compile
    python zoo/benchmarks/bench_learn.py --env mpe2 --steps 40000 --report-every 5000   # the long memory run
    python zoo/benchmarks/bench_learn.py --env mpe2 --steps 3000 --eval-every 500 --precision bf16   # a learning curve

``--eval-every N`` also prints a learning curve: every N steps, the mean team return of ``--eval-episodes``
deterministic episodes on a separate, seeded copy of the env (their time falls into the speed windows).

Only public constructor arguments are used (``--precision`` and ``--compile`` only when given), so the same
script measures an older checkout of the package (``PYTHONPATH=<checkout> python zoo/benchmarks/bench_learn.py``).
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_pemaddpg import MADDPG, PEMADDPG, make_stacked_vec_env


def rss_mb() -> float:
    """The process's resident memory now, MB."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def buffer_mb(model) -> float:
    """Bytes of the replay buffer's arrays filled so far (NumPy pages are touched as they are filled), MB."""
    buffer = model.replay_buffer
    rows = buffer.buffer_size if buffer.full else buffer.pos
    arrays = [value for value in vars(buffer).values() if hasattr(value, "nbytes") and getattr(value, "ndim", 0) > 1]
    return sum(array.nbytes / buffer.buffer_size * rows for array in arrays) / 2**20


def cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


class Report(BaseCallback):
    """
    Prints steps/s, RSS and buffer bytes every ``every`` steps; keeps the times at the window's ends; with an
    ``eval_env``, prints the mean return of ``eval_episodes`` deterministic episodes every ``eval_every`` steps.
    """

    def __init__(
        self, every: int, window: tuple[int, int], eval_env=None, eval_every: int = 0, eval_episodes: int = 10
    ):
        super().__init__()
        self.every, self.window = every, window
        self.eval_env, self.eval_every, self.eval_episodes = eval_env, eval_every, eval_episodes
        self.marks: dict[int, tuple[float, float]] = {}
        self.rows: list[tuple[int, float, float]] = []
        self._last = (0, time.perf_counter(), cpu_s())

    def _on_step(self) -> bool:
        step = self.num_timesteps
        if step in self.window:
            self.marks[step] = (time.perf_counter(), cpu_s())
        if step % self.every == 0:
            last_step, last_wall, last_cpu = self._last
            wall, cpu = time.perf_counter(), cpu_s()
            rss, filled = rss_mb(), buffer_mb(self.model)
            self.rows.append((step, rss, filled))
            print(
                f"{step:>7} steps  {(step - last_step) / (wall - last_wall):7.1f} steps/s wall "
                f"{(step - last_step) / max(cpu - last_cpu, 1e-9):7.1f} steps/s cpu  RSS {rss:7.0f} MB  "
                f"buffer {filled:6.0f} MB  RSS-buffer {rss - filled:7.0f} MB  load {os.getloadavg()[0]:.2f}",
                flush=True,
            )
            self._last = (step, wall, cpu)
        if self.eval_env is not None and step % self.eval_every == 0:
            mean, std = evaluate_policy(self.model, self.eval_env, self.eval_episodes, deterministic=True)
            n = self.eval_episodes
            print(f"{step:>7} steps  eval mean return {mean:8.2f} +- {std:.2f} ({n} episodes)", flush=True)
        return True


def make_env(name: str):
    if name == "mpe2":
        from mpe2 import simple_spread_v4

        return simple_spread_v4.parallel_env(N=3, continuous_actions=True, max_cycles=25)
    import importlib

    # Imported by name: an older checkout of the package has no task v1.
    return importlib.import_module(f"urban_uav.urban_inspection_{name[len('urban_') :]}").parallel_env()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=["pemaddpg", "maddpg"], default="pemaddpg")
    parser.add_argument("--env", choices=["urban_v0", "urban_v1", "mpe2"], default="urban_v0")
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--window", type=int, nargs=2, default=[1500, 5000], help="the measured steps")
    parser.add_argument("--report-every", type=int, default=500)
    parser.add_argument("--precision", choices=["fp32", "bf16"], default=None)
    parser.add_argument("--compile", action="store_true", help="torch.compile the losses")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval-every", type=int, default=0, help="steps between learning-curve points (0: none)")
    parser.add_argument("--eval-episodes", type=int, default=10)
    args = parser.parse_args()
    try:  # a choice that learn() keeps (an older checkout has no runtime.set_num_threads: torch's is its setting)
        from sb3_pemaddpg.common.runtime import set_num_threads
    except ImportError:
        set_num_threads = th.set_num_threads
    set_num_threads(args.threads)
    kwargs = {}
    if args.precision is not None:
        kwargs["precision"] = args.precision
    if args.compile:
        kwargs["compile_losses"] = True
    algo = PEMADDPG if args.algo == "pemaddpg" else MADDPG
    print(
        f"{args.algo} on {args.env}, {kwargs or 'defaults'}, {args.threads} thread(s); torch {th.__version__}; "
        f"load average {os.getloadavg()}",
        flush=True,
    )
    model = algo(make_env(args.env), seed=args.seed, device="cpu", **kwargs)
    eval_env = None
    if args.eval_every > 0:
        eval_env = make_stacked_vec_env(lambda: make_env(args.env), seed=10_000 + args.seed)
    report = Report(args.report_every, tuple(args.window), eval_env, args.eval_every, args.eval_episodes)
    start = time.perf_counter()
    model.learn(args.steps, callback=report)
    first, last = args.window
    if first in report.marks and last in report.marks:
        (wall0, cpu0), (wall1, cpu1) = report.marks[first], report.marks[last]
        n = last - first
        print(
            f"steps {first}-{last}: {n / (wall1 - wall0):.1f} steps/s wall, {n / (cpu1 - cpu0):.1f} steps/s cpu, "
            f"{1000 * (wall1 - wall0) / n:.1f} ms/step"
        )
    print(f"total {time.perf_counter() - start:.0f} s; load average after {os.getloadavg()}")
    by_step = {step: rss - filled for step, rss, filled in report.rows}
    if 5000 in by_step and args.steps in by_step and args.steps > 5000:
        print(f"RSS-buffer at {args.steps} / at 5000: {by_step[args.steps] / by_step[5000]:.2f}x")


if __name__ == "__main__":
    main()
