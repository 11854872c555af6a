"""What task v2's reward pays a follower for following, in its own terms (issue 31, diagnosis (2)).

A one-dimensional model: the follower flies straight behind the leader, headings aligned, outside or inside the
+-10 % tolerance; its own per-step terms are v2's formation ("closing": -w/2 (1 - p), p = the closing rate on
|d - d_form| over v_max dt, 0 within the tolerance; w = 0.15) and velocity (-0.5 * 0.1 * |v - v_L| / v_max, the
heading part 0). Speeds change at once (the SpeedHold's lag ignored). Prints the per-step reward against the
follower's speed, and the discounted (gamma 0.99) sum of the two terms over a remaining mission of T steps for
three behaviours from a gap g beyond the tolerance's edge: hover (2.5 m/s, what the learned followers fly), keep
pace (v_L) and catch up (v_max until in tolerance, then v_L). The shared terms (time, team, +-100) do not depend
on the follower's speed here (no crash), so this is all the reward's difference between the behaviours.

    python results/formation_v3/scripts/value_of_following.py
"""

from __future__ import annotations

import csv
import subprocess
from pathlib import Path

import numpy as np
import torch as th

from urban_uav.urban_inspection_v2 import REWARD_WEIGHTS

ROOT = Path(__file__).resolve().parents[1]
V_MAX, DT, D_FORM, TOL, GAMMA = 18.0, 0.5, 300.0, 30.0, 0.99
W_F, W_V = REWARD_WEIGHTS.formation, REWARD_WEIGHTS.velocity


def step_reward(v: float, v_l: float, in_tol: bool) -> float:
    closing = float(np.clip((v - v_l) * DT / (V_MAX * DT), -1.0, 1.0))
    formation = 0.0 if in_tol else -0.5 * W_F * (1.0 - closing)
    return formation - 0.5 * W_V * abs(v - v_l) / V_MAX


def rollout(policy: str, gap: float, v_l: float, horizon: int) -> tuple[float, int | None]:
    """Discounted own-term return, and the step the tolerance is reached (None: never)."""
    e = gap  # metres beyond the tolerance's edge (d - d_form - TOL); <= 0: inside
    g, reached = 0.0, (0 if gap <= 0 else None)
    for t in range(horizon):
        if policy == "hover":
            v = 2.5
        elif policy == "pace":
            v = v_l
        else:
            v = V_MAX if e > 0 else v_l
        e -= (v - v_l) * DT
        inside = -2 * TOL <= e <= 0
        if inside and reached is None:
            reached = t + 1
        g += GAMMA**t * step_reward(v, v_l, inside)
    return g, reached


def main() -> None:
    th.set_num_threads(1)
    print("uptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    print(f"weights: formation {W_F}, velocity {W_V}; per-step reward outside the tolerance against the follower's speed:")
    for v_l in (6.4, 9.8, 14.7):
        vals = {v: step_reward(v, v_l, False) for v in (0.0, 2.5, v_l, min(v_l + 3, V_MAX), V_MAX)}
        print(f"  v_L {v_l:4.1f}: " + ", ".join(f"v {v:4.1f} -> {r:+.4f}" for v, r in vals.items())
              + f"; in tolerance at v_L: {step_reward(v_l, v_l, True):+.4f}")
    rows = []
    for v_l, horizon, who in ((6.4, 310, "planner's leader"), (9.8, 260, "MADDPG's leader"), (14.7, 240, "PE-MADDPG's leader")):
        for gap in (0.0, 100.0, 270.0, 536.0):
            out = {p: rollout(p, gap, v_l, horizon) for p in ("hover", "pace", "catch_up")}
            rows.append(dict(leader=who, v_L=v_l, T=horizon, gap_m=gap, hover=out["hover"][0], keep_pace=out["pace"][0],
                             catch_up=out["catch_up"][0], catch_up_reaches_step="never" if out["catch_up"][1] is None else out["catch_up"][1],
                             catch_up_minus_pace=out["catch_up"][0] - out["pace"][0],
                             pace_minus_hover=out["pace"][0] - out["hover"][0]))  # fmt: skip
    cols = list(rows[0])
    print("| " + " | ".join(cols) + " |\n|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(f"{r[c]:.2f}" if isinstance(r[c], float) else str(r[c]) for c in cols) + " |")
    with open(ROOT / "t2_value_of_following.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    print(f"for scale: the +-100 terminal terms discounted over T steps: 100 * 0.99^240 = {100 * GAMMA**240:.1f}, "
          f"100 * 0.99^100 = {100 * GAMMA**100:.1f}; the largest discounted own-term gap, w/2 / (1 - gamma) = "
          f"{0.5 * W_F / (1 - GAMMA):.1f}")


if __name__ == "__main__":
    main()
