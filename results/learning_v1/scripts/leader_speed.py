"""Leader speed against the followers' distance to it: do the followers fall behind because the leader flies at
the speed limit? A policy zip (or the planner with --planner) on the first 20 evaluation seeds
(docs/experiments/who_fails.md).

    python results/learning_v1/scripts/leader_speed.py results/learning_v1/policies/<zip>
    python results/learning_v1/scripts/leader_speed.py --planner speed
"""

import sys

import numpy as np
import torch

from pemaddpg_zoo import registry, runs
from pemaddpg_zoo.episodes import play_episodes
from pemaddpg_zoo.registry import make_env_fn

torch.set_num_threads(1)
if sys.argv[1] == "--planner":
    env_fn = make_env_fn("urban_inspection_v1", {"speed_control": sys.argv[2]})
    agent, spec, label = registry.scripted_planner(env_fn), None, f"planner ({sys.argv[2]})"
else:
    agent, env_fn, info = runs.load_policy_zip(sys.argv[1])
    spec, label = registry.get_algo(info["algo"]), sys.argv[1]
env = env_fn()
dt, d_form, v_max = env.unwrapped.config.dt, env.unwrapped.config.formation_distance, env.unwrapped.limits.v_max
speeds, errors, behind, trailing = [], [], [], []
TRAIL = 50.0  # m: a follower this close to a point the leader has already flown through trails it


def on_end(index, record, history):
    pos = history.positions_array()  # (T + 1, N, 3)
    speeds.append(np.linalg.norm(np.diff(pos[:, 0], axis=0), axis=1) / dt)
    d = np.linalg.norm(pos[1:, 1:] - pos[1:, :1], axis=2)  # (T, followers)
    errors.append(np.abs(d - d_form) / d_form)
    behind.append(d > 2 * d_form)
    # Too far followers: on the leader's earlier path (within TRAIL of a point it passed), or off it?
    lead = pos[:-1, 0, :2]  # the leader's points up to each step t (row s <= t)
    for i in range(1, pos.shape[1]):
        gap = np.linalg.norm(pos[1:, i, None, :2] - lead[None], axis=2)  # (t, s)
        gap[np.triu_indices_from(gap, k=1)] = np.inf  # only points the leader had reached by step t
        far = d[:, i - 1] > (1.0 + 0.1) * d_form
        trailing.append(gap.min(axis=1)[far] < TRAIL)


records = play_episodes(agent, env_fn, runs.EVAL_SEEDS[:20], spec, on_episode_end=on_end)
v, e, b = np.concatenate(speeds), np.concatenate(errors), np.concatenate(behind)
print(f"{label}: MCR {100 * np.mean([r['MCR'] for r in records]):.0f} % on 20 seeds")
print(f"  leader speed: mean {v.mean():.1f} m/s, {100 * (v > 0.95 * v_max).mean():.0f} % of steps above 0.95 v_max ({v_max:.0f})")
print(f"  followers: median formation error {100 * np.median(e):.0f} %, {100 * (e <= 0.1).mean():.0f} % of follower-steps "
      f"within tolerance, {100 * b.mean():.0f} % beyond 2 d_form (where the capped cost is flat)")
tr = np.concatenate(trailing)
print(f"  followers too far (beyond d_form + 10 %): {len(tr)} follower-steps, {100 * tr.mean():.0f} % of them within "
      f"{TRAIL:.0f} m of the leader's earlier path (trailing it)")
