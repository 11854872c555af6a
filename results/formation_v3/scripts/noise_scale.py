"""Exploration noise against the action a follower needs to close its formation gap (issue 31, diagnosis (3)).

1. PE-MADDPG's adaptive sigma along the committed policy's training run, replayed from that run's training
   episodes (results/learning_v1/pilot_closing/pemaddpg_seed2/episodes.csv: sigma starts at 0.2, +0.02 after a
   failed and -0.02 after a successful training episode, within [0.02, 0.5], episodes ending before
   learning_starts = 5 000 leave it unchanged: AdaptiveGaussianNoise and PEMADDPG._update_info_buffer).
   MADDPG's is fixed at 0.2.
2. What i.i.d. Gaussian noise of scale sigma on the speed action ([-1, 1] onto [0, 18] m/s, SpeedHold gain
   0.5 1/s, dt 0.5 s, follower acceleration bound 1.5 m/s^2) does to a follower's along-track position over
   H steps (Monte Carlo of the env's own SpeedHold law), against the gap a follower has to close.

    python results/formation_v3/scripts/noise_scale.py
"""

from __future__ import annotations

import csv
import subprocess
from pathlib import Path

import numpy as np
import torch as th

from urban_uav import urban_inspection_v2

ROOT = Path(__file__).resolve().parents[1]
RUN = Path("results/learning_v1/pilot_closing/pemaddpg_seed2/episodes.csv")


def sigma_trajectory(path: Path, start=0.2, lo=0.02, hi=0.5, step=0.02, learning_starts=5000):
    ts, sig, s = [], [], start
    for row in csv.DictReader(open(path)):
        t = int(row["timesteps"])
        if t >= learning_starts:
            s = float(np.clip(s + (-step if int(row["is_success"]) else step), lo, hi))
        ts.append(t)
        sig.append(s)
    return np.array(ts), np.array(sig)


def displacement(sigma: float, horizon: int, v0: float = 10.0, n: int = 4000, seed: int = 0) -> np.ndarray:
    """Along-track position (m) of a noisy follower minus a noiseless one after `horizon` steps."""
    env = urban_inspection_v2.parallel_env()
    hold, dt, acc = env.config.speed_hold, env.config.dt, env.limits.follower_accel
    rng = np.random.default_rng(seed)
    a0 = 2.0 * (v0 - hold.low) / (hold.high - hold.low) - 1.0
    v = np.full(n, v0)
    x = np.zeros(n)
    for _ in range(horizon):
        a = np.clip(a0 + rng.normal(0.0, sigma, n), -1.0, 1.0)
        v = v + dt * np.clip(hold.gain * (hold.command(a) - v), -acc, acc)
        x += v * dt
    return x - v0 * dt * horizon


def main() -> None:
    th.set_num_threads(1)
    print("uptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    ts, sig = sigma_trajectory(RUN)
    rows = []
    for a, b in ((5_000, 50_000), (50_000, 100_000), (100_000, 150_001)):
        m = (ts >= a) & (ts < b)
        rows.append(dict(window=f"{a // 1000}k-{b // 1000}k", episodes=int(m.sum()), sigma_mean=sig[m].mean(),
                         at_floor=(sig[m] <= 0.0201).mean(), at_ceiling=(sig[m] >= 0.4999).mean()))  # fmt: skip
    print("PE-MADDPG adaptive sigma along the committed policy's run (seed 2, pilot_closing):")
    for r in rows:
        print(f"  {r['window']:10s} {r['episodes']:4d} episodes: mean sigma {r['sigma_mean']:.3f}, "
              f"{100 * r['at_floor']:.0f} % at the 0.02 floor, {100 * r['at_ceiling']:.0f} % at the 0.5 ceiling")
    with open(ROOT / "noise_sigma_windows.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    out = []
    for sigma in (0.02, 0.2, 0.5):
        for horizon in (20, 100):
            d = displacement(sigma, horizon)
            out.append(dict(sigma=sigma, horizon_steps=horizon, speed_cmd_std_ms=9 * sigma,
                            displacement_std_m=d.std(), displacement_p95_m=np.percentile(np.abs(d), 95)))  # fmt: skip
            print(f"  sigma {sigma:.2f} (speed command std {9 * sigma:.2f} m/s), {horizon:3d} steps: along-track "
                  f"displacement std {d.std():5.1f} m, 95th pct |.| {np.percentile(np.abs(d), 95):5.1f} m")
    with open(ROOT / "noise_displacement.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(out[0]))
        w.writeheader()
        w.writerows(out)


if __name__ == "__main__":
    main()
