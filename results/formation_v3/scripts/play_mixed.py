"""Mixed teams on urban_inspection_v2: which side limits formation keeping (issue 31, diagnosis (1)-(3)).

Every step, the learned policy's actions and the scripted planner's actions are computed on the same joint
observation; the team flies the leader's action from one source and the followers' from the other:

    learned_all   leader learned, followers learned   (condition c)
    lead_learned  leader learned, followers planner   (condition a)
    lead_planner  leader planner, followers learned   (condition b)
    planner_all   leader planner, followers planner   (condition d; once, it has no policy)

Deterministic policies, task v2 (max_steps 1000), the first N VALIDATION seeds (500 000...; never the dev or
test blocks). ``obs_ref`` is each agent's observed ``ref`` block (columns 7-17: leader vector, distance,
formation-slot vector, slot distance, relative velocity; squashed v / (|v| + 100 m)) before the step. Writes per condition an episodes CSV and a per-step NPZ (positions-derived quantities, reward
terms, both action sources) under results/formation_v3/data/ for analyze.py.

    python results/formation_v3/scripts/play_mixed.py --episodes 50 [--policies pemaddpg maddpg]
    python results/formation_v3/scripts/play_mixed.py --episodes 50 --follower-noise 0.2 \
        --conditions planner_all learned_all lead_learned
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import time
from pathlib import Path

import numpy as np
import torch as th

from pemaddpg_zoo import runs
from pemaddpg_zoo.seeds import SEED_SPLITS
from urban_uav import urban_inspection_v2
from urban_uav.city import point_box_distance
from urban_uav.planner import ScriptedPlanner
from urban_uav.rewards import TERM_NAMES

ROOT = Path(__file__).resolve().parents[1]
POLICIES = {
    "pemaddpg": "results/learning_v1/policies/pemaddpg_v2_from_scratch_best_of_3_seeds.policy.zip",
    "maddpg": "results/learning_v1/policies/maddpg_v2_from_scratch_best_of_3_seeds.policy.zip",
}


def learned_actions(model, obs: np.ndarray) -> np.ndarray:
    """The deterministic joint action (n_agents, 3) in [-1, 1] of a stacked model (no VecNormalize in these zips)."""
    with th.no_grad():
        scaled = model.actor(th.as_tensor(obs[None]))[0].numpy()
    return np.clip(model.policy.unscale_action(scaled), -1.0, 1.0)


def play(env, planner, model, source: tuple[str, str], seeds: list[int], noise: float = 0.0) -> tuple[list[dict], dict]:
    """Play one episode per seed; source = (leader's, followers') action source, each "learned" or "planner";
    ``noise`` > 0 adds i.i.d. Gaussian noise of that scale to the followers' flown actions (clipped to [-1, 1]),
    as the training's exploration does, from a generator seeded with the episode's seed."""
    cfg = env.config
    n = cfg.n_agents
    d_form = cfg.formation_distance
    rows, steps = [], {k: [] for k in ("episode", "t", "speed", "dist", "slot_err", "building", "uav", "wall",
                                           "terms", "act_learned", "act_planner", "act_flown", "obs_ref", "pos", "heading")}  # fmt: skip
    slots = env._slots
    for ep, seed in enumerate(seeds):
        obs_d, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        t, t0 = 0, time.perf_counter()
        while env.agents:
            obs = np.stack([obs_d[a] for a in env.possible_agents]).astype(np.float32)
            a_plan = planner.act_array(obs)
            a_learn = learned_actions(model, obs) if model is not None else a_plan
            flown = np.empty((n, 3))
            flown[0] = a_learn[0] if source[0] == "learned" else a_plan[0]
            flown[1:] = a_learn[1:] if source[1] == "learned" else a_plan[1:]
            if noise > 0.0:
                flown[1:] = np.clip(flown[1:] + rng.normal(0.0, noise, flown[1:].shape), -1.0, 1.0)
            steps["obs_ref"].append(obs[:, 7:18].copy())  # the ref block the actions were computed from
            obs_d, _, _, _, infos = env.step(dict(zip(env.possible_agents, flown)))
            t += 1
            pos = env._pos
            rel = pos[1:] - pos[0]
            c, s = np.cos(env._heading[0]), np.sin(env._heading[0])
            slot_world = pos[0, :2] + np.stack((c * slots[:, 0] - s * slots[:, 1], s * slots[:, 0] + c * slots[:, 1]), 1)
            box_d = point_box_distance(pos, env._box_min, env._box_max)
            pair = np.linalg.norm(pos[:, None] - pos[None], axis=2)
            np.fill_diagonal(pair, np.inf)
            steps["episode"].append(ep)
            steps["t"].append(t)
            steps["speed"].append(env._speed.copy())
            steps["pos"].append(pos.astype(np.float32))
            steps["heading"].append(env._heading.astype(np.float32))
            steps["dist"].append(np.linalg.norm(rel, axis=1))
            steps["slot_err"].append(np.linalg.norm(np.c_[slot_world - pos[1:, :2], rel[:, 2]], axis=1))
            steps["building"].append(box_d.min(axis=1) if box_d.shape[1] else np.full(n, np.inf))
            steps["uav"].append(pair.min(axis=1))
            steps["wall"].append(env.airspace.wall_distances(pos).min(axis=1))
            steps["terms"].append(np.array([[infos[a]["reward_terms"][k] for k in TERM_NAMES] for a in env.possible_agents]))
            steps["act_learned"].append(a_learn)
            steps["act_planner"].append(a_plan)
            steps["act_flown"].append(flown)
        end = infos["leader"]["episode_metrics"]
        rows.append({"seed": seed, **{k: end[k] for k in ("MCR", "OAR", "FKR", "FT", "end_cause", "end_detail",
                                                            "end_agents")}, "wall_s": time.perf_counter() - t0})  # fmt: skip
    arrays = {k: np.asarray(v) for k, v in steps.items()}
    arrays["d_form"] = np.array(d_form)
    return rows, arrays


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--policies", nargs="+", default=list(POLICIES))
    parser.add_argument("--out", default=str(ROOT / "data"))
    parser.add_argument("--conditions", nargs="+", default=["planner_all", "learned_all", "lead_learned", "lead_planner"])
    parser.add_argument("--follower-noise", type=float, default=0.0,
                        help="Gaussian noise on the followers' actions (tags get a _noise<sigma> suffix)")
    args = parser.parse_args()
    th.set_num_threads(1)
    seeds = SEED_SPLITS.seeds("validation", args.episodes)  # 500 000 ... : validation block only
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print("uptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip(), flush=True)
    env = urban_inspection_v2.parallel_env(max_steps=1000)
    planner = ScriptedPlanner(env)
    runs_todo = [("planner", None, ("planner", "planner"), "planner_all")] if "planner_all" in args.conditions else []
    for name in args.policies:
        model, _, info = runs.load_policy_zip(POLICIES[name], device="cpu")
        assert info["env_kwargs"].get("max_steps", 1000) == 1000
        for cond, src in (("learned_all", ("learned", "learned")), ("lead_learned", ("learned", "planner")),
                          ("lead_planner", ("planner", "learned"))):  # fmt: skip
            if cond in args.conditions:
                runs_todo.append((name, model, src, cond))
    for name, model, src, cond in runs_todo:
        t0 = time.perf_counter()
        rows, arrays = play(env, planner, model, src, seeds, args.follower_noise)
        tag = f"{name}_{cond}" if name != "planner" else cond
        if args.follower_noise > 0.0:
            tag += f"_noise{args.follower_noise:g}"
        with open(out / f"{tag}.episodes.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        np.savez_compressed(out / f"{tag}.steps.npz", **arrays)
        mcr = np.mean([r["MCR"] for r in rows])
        fkr = np.mean([r["FKR"] for r in rows])
        print(f"{tag:28s} {len(rows)} episodes, {len(arrays['t'])} steps, {time.perf_counter() - t0:6.1f} s: "
              f"MCR {100 * mcr:.0f} %, FKR {100 * fkr:.1f} %", flush=True)  # fmt: skip
    print("uptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip(), flush=True)


if __name__ == "__main__":
    main()
