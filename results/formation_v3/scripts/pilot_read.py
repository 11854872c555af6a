"""The pilot table's followers' columns: a pilot's final model flown once on the 100 dev seeds (issue 31).

``zoo/evaluate.py --split dev -n 100`` gives MCR, OAR, FKR, FT and the end causes of the same episodes
(deterministic policies: this script flies exactly the episodes evaluate.py flies); this adds the followers'
mean speed and the share of follower-steps inside the formation tolerance (``|d - d_form| / d_form <= tol``,
the FKR quantity per follower), and the share of steps too far / too close.

    python results/formation_v3/scripts/pilot_read.py --algo maddpg --run-dir <run> --out <pilot folder>/followers.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch as th
import yaml

from pemaddpg_zoo import registry, runs
from pemaddpg_zoo.seeds import SEED_SPLITS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", required=True)
    parser.add_argument("--run-dir", required=True, type=Path)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--out", required=True, type=Path)
    args = parser.parse_args()
    th.set_num_threads(1)
    config = yaml.safe_load((args.run_dir / "config.yml").read_text())
    env_id, env_kwargs = config["env"], config.get("env_kwargs") or {}
    model_file = args.run_dir / f"{registry.env_name(env_id)}.zip"
    model = runs.load_model_file(model_file, args.algo, device="cpu")
    env = registry.get_env_factory(env_id)(**env_kwargs)
    cfg = env.unwrapped.config if hasattr(env, "unwrapped") else env.config
    d_form, tol = cfg.formation_distance, cfg.formation_tolerance
    speeds, errors = [], []
    for seed in SEED_SPLITS.seeds("dev", args.episodes):
        obs_d, _ = env.reset(seed=seed)
        while env.agents:
            obs = np.stack([obs_d[a] for a in env.possible_agents]).astype(np.float32)
            actions, _ = model.predict(obs, deterministic=True)
            obs_d, _, _, _, _ = env.step(dict(zip(env.possible_agents, actions)))
            raw = env.unwrapped if hasattr(env, "unwrapped") else env
            pos = raw._pos
            speeds.append(raw._speed[1:].copy())
            errors.append((np.linalg.norm(pos[1:] - pos[0], axis=1) - d_form) / d_form)
    speed, error = np.concatenate(speeds), np.concatenate(errors)
    result = {
        "run_dir": str(args.run_dir),
        "env": env_id,
        "env_kwargs": env_kwargs,
        "split": "dev",
        "episodes": args.episodes,
        "follower_steps": int(speed.size),
        "follower_speed_mean": float(speed.mean()),
        "follower_share_in_tolerance": float(np.mean(np.abs(error) <= tol)),
        "follower_share_too_far": float(np.mean(error > tol)),
        "follower_share_too_close": float(np.mean(error < -tol)),
    }
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
