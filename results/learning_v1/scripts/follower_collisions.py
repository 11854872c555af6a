"""Where the followers hit buildings: their distance to the leader, the formation error and the leader's clearance
at the failing step, for a policy zip on the 100 evaluation seeds (docs/experiments/who_fails.md).

    python results/learning_v1/scripts/follower_collisions.py results/learning_v1/policies/<zip>
"""

import sys

import numpy as np

from pemaddpg_zoo import registry, runs
from pemaddpg_zoo.episodes import play_episodes

zip_path = sys.argv[1]
agent, env_fn, info = runs.load_policy_zip(zip_path)
cfg = env_fn().unwrapped.config
rows = []


def on_end(index, record, history):
    failed = record["end_agents"].split()
    if record["end_detail"] != "building":
        return
    pos = history.positions_array()  # (T + 1, N, 3)
    d = np.linalg.norm(pos[-1, 1:] - pos[-1, 0], axis=1)
    for name in failed:
        if name.startswith("follower"):
            i = int(name.split("_")[1])
            rows.append((record["seed"], name, d[i], abs(d[i] - cfg.formation_distance) / cfg.formation_distance,
                         len(pos) - 1))


import torch

torch.set_num_threads(1)
records = play_episodes(agent, env_fn, runs.EVAL_SEEDS[:100], registry.get_algo(info["algo"]), on_episode_end=on_end)
print(f"{zip_path}: {len(rows)} follower building collisions")
for seed, name, dist, err, t in rows:
    print(f"  seed {seed} {name}: step {t}, leader distance {dist:.0f} m, formation error {100 * err:.0f} %")
if rows:
    errs = np.array([r[3] for r in rows])
    print(f"  within the +-10 % tolerance: {int((errs <= 0.1).sum())} of {len(rows)}; median error {100 * np.median(errs):.0f} %")
