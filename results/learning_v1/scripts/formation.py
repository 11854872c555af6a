"""Why the followers do not keep the formation, measured on a trained model: their speed, their distance to the
leader and how often the formation cost is at its cap (no gradient toward the leader).

Plays the model's deterministic policy on the validation seeds of the study (task v1, 1 000-step limit) and
prints per episode: the end, FKR, per follower the median of (distance to the leader - d_form), the share of
steps within the FKR tolerance (+-30 m), the share at the formation cost's cap (|d - d_form| >= d_form, where
``-w min(|d - d_form| / d_form, 1)`` is flat), mean speeds, and each follower's summed formation term; then
the means over episodes.

    python results/learning_v1/scripts/formation.py --algo pemaddpg --model <model>.zip [--episodes 20]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch as th

from pemaddpg_zoo import runs
from sb3_pemaddpg import ParallelEnvToGymEnv
from urban_uav import urban_inspection_v1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=["pemaddpg", "maddpg"], required=True)
    parser.add_argument("--model", required=True, help="a model zip (a policy-only zip too)")
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = runs.load_model_file(args.model, args.algo, device="cpu")
    par_env = urban_inspection_v1.parallel_env(max_steps=1000)
    env = ParallelEnvToGymEnv(par_env)
    d_form = par_env.config.formation_distance
    tolerance = par_env.config.formation_tolerance * d_form
    followers = par_env.possible_agents[1:]
    rows = []
    for seed in runs.validation_seeds(args.episodes):
        obs, _ = env.reset(seed=seed)
        done, deviation, speed, formation = False, [], [], np.zeros(len(followers))
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            positions = par_env._pos  # the env's state after the step, (n_agents, 3)
            deviation.append(np.linalg.norm(positions[1:] - positions[0], axis=1) - d_form)
            speed.append(par_env._speed.copy())
            formation += [info["agent_infos"][f]["reward_terms"]["formation"] for f in followers]
        deviation, speed = np.array(deviation), np.array(speed)
        end = info["episode_metrics"]
        row = dict(seed=seed, steps=len(deviation), end=end["end_detail"] or end["end_cause"], FKR=end["FKR"],
                   median_dev=np.median(deviation, axis=0), in_tol=(np.abs(deviation) <= tolerance).mean(axis=0),
                   capped=(np.abs(deviation) >= d_form).mean(axis=0), speed=speed.mean(axis=0),
                   formation=formation)  # fmt: skip
        rows.append(row)
        print(f"{seed} {row['steps']:4d} {row['end']:8s} FKR {row['FKR']:.3f}  median d-d_form "
              f"{np.round(row['median_dev']).astype(int)}  in tolerance {np.round(row['in_tol'], 2)}  at the cap "
              f"{np.round(row['capped'], 2)}  speed (leader, followers) {np.round(row['speed'], 1)}  "
              f"formation term {np.round(formation, 1)}")  # fmt: skip
    mean = {k: np.mean([r[k] for r in rows], axis=0) for k in ("FKR", "in_tol", "capped", "speed")}
    print(f"mean over {len(rows)} episodes: FKR {mean['FKR']:.3f}, per follower in tolerance "
          f"{np.round(mean['in_tol'], 2)}, at the cap {np.round(mean['capped'], 2)}; mean speed (leader, followers) "
          f"{np.round(mean['speed'], 1)} m/s")  # fmt: skip


if __name__ == "__main__":
    main()
