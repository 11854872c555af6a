"""Microseconds per ``step()`` of the urban inspection env under random actions.

Usage::

    python zoo/benchmarks/bench_env.py                # default env and 8 followers
    python zoo/benchmarks/bench_env.py --steps 20000  # longer run
    python zoo/benchmarks/bench_env.py --planner 100  # also the scripted planner's metrics over 100 seeded episodes

Resets are timed apart from steps. Random actions crash early, so the run resets often; the step
figure excludes those resets. Numbers are reported, never asserted in tests.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from urban_uav import ScriptedPlanner, aggregate_metrics, urban_inspection_v0


def time_steps(n_steps: int, seed: int = 0, **settings) -> tuple[float, float]:
    """Mean microseconds per ``step()`` and per ``reset()`` with uniform random actions.

    :param n_steps: steps to time.
    :param seed: seeds the env and the actions.
    :param settings: env keyword arguments.
    """
    env = urban_inspection_v0.parallel_env(**settings)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    step_time = reset_time = 0.0
    resets = 0
    agents = env.possible_agents
    for _ in range(n_steps):
        actions = {a: rng.uniform(-1.0, 1.0, 3).astype(np.float32) for a in agents}
        t0 = time.perf_counter()
        env.step(actions)
        step_time += time.perf_counter() - t0
        if not env.agents:
            t0 = time.perf_counter()
            env.reset()
            reset_time += time.perf_counter() - t0
            resets += 1
    return 1e6 * step_time / n_steps, 1e6 * reset_time / max(resets, 1)


def evaluate_planner(n_episodes: int, seed: int = 0, **settings) -> dict[str, float]:
    """Aggregate metrics of the scripted planner over seeded episodes ``seed .. seed + n - 1``.

    :param n_episodes: episodes.
    :param seed: first seed.
    :param settings: env keyword arguments.
    """
    env = urban_inspection_v0.parallel_env(**settings)
    planner = ScriptedPlanner(env)
    results = []
    for k in range(n_episodes):
        obs, _ = env.reset(seed=seed + k)
        infos: dict = {}
        while env.agents:
            obs, _, _, _, infos = env.step(planner.act(obs))
        results.append(infos["leader"]["episode_metrics"])
    return aggregate_metrics(results)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=5000, help="steps timed per configuration")
    parser.add_argument(
        "--planner",
        type=int,
        default=0,
        metavar="N",
        help="also run the scripted planner on N seeded episodes of the default env",
    )
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()}")
    for label, settings in (("default (2 followers)", {}), ("8 followers", {"n_followers": 8})):
        step_us, reset_us = time_steps(args.steps, **settings)
        print(f"{label:22s}: {step_us:7.1f} us/step  ({reset_us:7.0f} us/reset)")
    if args.planner:
        t0 = time.perf_counter()
        agg = evaluate_planner(args.planner)
        print(
            f"scripted planner over {args.planner} seeded episodes (seeds 0..{args.planner - 1}): "
            f"MCR {agg['MCR']:.1f} %  OAR {agg['OAR']:.1f} %  FKR {agg['FKR']:.1f} %  "
            f"FT {agg['FT']:.1f}  FD {agg['FD']:.1f} m  EP {agg['EP']:.1f}  "
            f"(n_success {agg['n_success']:.0f}, {time.perf_counter() - t0:.1f} s)"
        )
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
