"""Does a follower's critic point its actor toward the formation? Measured on a trained model.

Plays the model's deterministic policy on validation seeds. At every step where a follower is outside the
formation tolerance, it compares two directions for each of the follower's first two actions (speed or
acceleration, heading):

- the **formation direction**: on a copy of the env, the follower's action moved by +-delta (the other
  agents' actions kept) and one step taken; the sign of the change that reduces |d - d_form| after the step;
- the **actor's direction**: the sign of dQ_i / da_i at the policy's action, from the critic the actor
  follows (``critic``, Q1 with twin critics), the other agents' actions held at theirs;
- as a check of the method, the **planner's direction**: the sign of (planner's action - policy's action) in
  the same state (the scripted planner keeps the formation).

Agreement near 50 % means the critic does not tell the follower's actor which way the formation lies; the
formation cost can only teach through it. Also prints, for contrast, the leader's agreement with the direction
that reduces its distance to the target.

    python results/learning_v1/scripts/follower_gradient.py <policy zip or model zip> [--episodes 10]
    python results/learning_v1/scripts/follower_gradient.py <model zip> --algo maddpg --env urban_inspection_v3 \
        --env-kwargs leader_formation_weight:1.0 leader_velocity_term:False     # a task v3 pilot
"""

from __future__ import annotations

import argparse
import copy

import numpy as np
import torch as th

from pemaddpg_zoo import runs
from pemaddpg_zoo.hyperparams import StoreDict
from pemaddpg_zoo.registry import make_env_fn
from urban_uav.planner import ScriptedPlanner


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("model", help="a policy-only zip, or a model zip with --algo and --env-kwargs")
    parser.add_argument("--algo", default=None, help="for a model zip: pemaddpg or maddpg")
    parser.add_argument("--env-kwargs", type=str, nargs="+", action=StoreDict, default={},
                        help="for a model zip, as train.py's: e.g. speed_control:\"'speed'\"")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--env", default="urban_inspection_v1", help="for a model zip: the task it was trained on")
    parser.add_argument("--delta", type=float, default=0.2, help="the finite-difference step on the action")
    args = parser.parse_args()
    th.set_num_threads(1)
    if runs.read_policy_only_info(args.model) is not None:
        model, env_fn, _ = runs.load_policy_zip(args.model)
    else:
        if args.algo is None:
            parser.error("a model zip needs --algo (and the run's --env-kwargs)")
        model = runs.load_model_file(args.model, args.algo)
        env_fn = make_env_fn(args.env, args.env_kwargs)
    env = env_fn().unwrapped
    cfg = env.config
    tol = cfg.formation_tolerance * cfg.formation_distance
    planner = ScriptedPlanner(env)
    # (agent, action component, follower too far: True / too close: False / leader: None) -> hits
    agree: dict = {}
    planner_agree: dict = {}
    taken: dict = {}  # the same keys -> the policy's actions there
    outside_steps, follower_steps = 0, 0
    for seed in runs.validation_seeds(args.episodes):
        obs = env.reset(seed=seed)[0]
        while env.agents:
            o = np.stack([obs[a] for a in env.possible_agents]).astype(np.float32)
            with th.no_grad():
                scaled = model.actor(th.as_tensor(o[None]))[0]
            a = scaled.clone().requires_grad_(True)
            q = model.critic(th.as_tensor(o[None]), a[None])[0]
            grads = [th.autograd.grad(q[i], a, retain_graph=True)[0][i].numpy() for i in range(cfg.n_agents)]
            action = model.policy.unscale_action(scaled.numpy())
            plan = planner.act(obs)
            planned = np.stack([plan[a] for a in env.possible_agents])
            for i in range(cfg.n_agents):
                error_now, far = _error(env, i), None
                if i > 0:
                    follower_steps += 1
                    if error_now <= tol:
                        continue
                    outside_steps += 1
                    far = bool(np.linalg.norm(env._pos[i] - env._pos[0]) > cfg.formation_distance)
                for k in (0, 1):
                    up, down = (_error_after(env, action, i, k, s * args.delta) for s in (1.0, -1.0))
                    if abs(up - down) > 1e-6:
                        agree.setdefault((i, k, far), []).append(np.sign(grads[i][k]) == np.sign(down - up))
                        taken.setdefault((i, k, far), []).append(action[i, k])
                        if abs(planned[i, k] - action[i, k]) > 1e-3:
                            planner_agree.setdefault((i, k, far), []).append(
                                np.sign(planned[i, k] - action[i, k]) == np.sign(down - up)
                            )
            actions = dict(zip(env.possible_agents, action))
            obs, _, _, _, _ = env.step(actions)
    print(f"{args.model}: {args.episodes} validation episodes; followers outside the tolerance on "
          f"{100 * outside_steps / max(follower_steps, 1):.0f} % of follower-steps")
    names = {0: "speed/accel", 1: "heading"}
    where = {None: "", True: " (too far)", False: " (too close)"}
    for key in sorted(agree, key=lambda key: (key[0], key[1], str(key[2]))):
        i, k, far = key
        hits, check = agree[key], planner_agree.get(key, [])
        goal = "target distance" if i == 0 else "formation error"
        print(f"  {env.possible_agents[i] + where[far]:22s} {names[k]:11s}: dQ/da agrees with the {goal} direction "
              f"on {100 * np.mean(hits):3.0f} % of {len(hits):4d} steps; the planner's on "
              f"{100 * np.mean(check) if check else float('nan'):3.0f} % of {len(check)}; the policy's action "
              f"there: mean {np.mean(taken[key]):+.2f}, {100 * np.mean(np.abs(taken[key]) > 0.95):.0f} % beyond +-0.95")


def _error(env, i: int) -> float:
    """The leader's distance to the target (i = 0) or follower i's formation error |d - d_form|, m."""
    if i == 0:
        return float(np.linalg.norm(env._pos[0] - env.scenario.target))
    return abs(float(np.linalg.norm(env._pos[i] - env._pos[0])) - env.config.formation_distance)


def _error_after(env, action: np.ndarray, i: int, k: int, delta: float) -> float:
    trial = copy.deepcopy(env)
    moved = action.copy()
    moved[i, k] = np.clip(moved[i, k] + delta, -1.0, 1.0)
    trial.step_arrays(moved)
    return _error(trial, i)


if __name__ == "__main__":
    main()
