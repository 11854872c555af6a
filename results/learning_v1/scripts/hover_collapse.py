"""Why a deterministic validation episode times out: the leader's acceleration output and the critic's view of it.

For each snapshot (``rl_model_<steps>_steps.zip`` of a run trained with ``--save-freq``) it plays the deterministic
policy on validation seeds and prints, at a few steps of the first seed, the leader's speed, its acceleration
action and pre-activation, and the critics' Q_leader with the leader's acceleration swept over [-1, 1] (the other
actions the actors'); then, per seed, the end cause, the leader's mean acceleration action and speed, and the
critics' slopes dQ/da along the leader's acceleration at the actors' actions (what the actor's gradient follows).

    python results/learning_v1/scripts/hover_collapse.py --run-dir <run> --steps 170000 180000 --seeds 4
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch as th
import yaml

from pemaddpg_zoo import registry, runs
from sb3_pemaddpg import ParallelEnvToGymEnv

#: The leader's acceleration actions at which the critics are probed.
ACCEL_GRID = np.linspace(-1.0, 1.0, 9)
#: The steps of the first seed at which the critics are probed.
PROBE_STEPS = (0, 10, 30, 60)


def probe(policy, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Q_leader of both critics over :data:`ACCEL_GRID`, and the actor's leader acceleration and pre-activation."""
    o = th.as_tensor(obs, dtype=th.float32)[None]
    with th.no_grad():
        actions, pre = policy.actor(o), policy.actor.pre_activation(o)
        swept = actions.repeat(len(ACCEL_GRID), 1, 1)
        swept[:, 0, 0] = th.as_tensor(ACCEL_GRID, dtype=th.float32)
        o = o.repeat(len(ACCEL_GRID), 1, 1)
        q1 = policy.critic(o, swept)[:, 0].numpy()
        q2 = q1 if policy.critic_twin is None else policy.critic_twin(o, swept)[:, 0].numpy()
    return q1, q2, float(actions[0, 0, 0]), float(pre[0, 0, 0])


def slopes(policy, obs: np.ndarray) -> tuple[float, float, float]:
    """dQ1/da and dQ2/da along the leader's acceleration at the actors' actions, and Q1 (all for the leader)."""
    o = th.as_tensor(obs, dtype=th.float32)[None]
    with th.no_grad():
        actions = policy.actor(o)
    actions.requires_grad_(True)
    q1 = policy.critic(o, actions)[0, 0]
    (g1,) = th.autograd.grad(q1, actions)
    if policy.critic_twin is None:
        return float(g1[0, 0, 0]), float(g1[0, 0, 0]), float(q1.detach())
    (g2,) = th.autograd.grad(policy.critic_twin(o, actions)[0, 0], actions)
    return float(g1[0, 0, 0]), float(g2[0, 0, 0]), float(q1.detach())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", required=True)
    parser.add_argument("--algo", default="pemaddpg", choices=["pemaddpg", "maddpg"])
    parser.add_argument("--steps", type=int, nargs="+", required=True, help="the snapshots' environment steps")
    parser.add_argument("--seeds", type=int, default=4, help="validation seeds to play (from runs.VALIDATION_SEED)")
    parser.add_argument("--max-steps", type=int, default=300, help="steps played per episode")
    args = parser.parse_args()
    th.set_num_threads(1)
    run_dir = Path(args.run_dir)
    config = yaml.safe_load((run_dir / "config.yml").read_text())
    env_fn = registry.make_env_fn(config["env"], config.get("env_kwargs") or {})
    for steps in args.steps:
        model = runs.load_model_file(run_dir / f"rl_model_{steps}_steps.zip", args.algo, device="cpu")
        print(f"== snapshot at {steps} steps")
        for k, seed in enumerate(runs.validation_seeds(args.seeds)):
            env = ParallelEnvToGymEnv(env_fn())
            obs, _ = env.reset(seed=seed)
            uav = env.parallel_env.unwrapped
            accel, speed, cause = [], [], "running"
            grads = []
            for t in range(args.max_steps):
                if k == 0 and t in PROBE_STEPS:
                    q1, q2, a, pre = probe(model.policy, obs)
                    print(f"  seed {seed} t={t:2d} v={uav._speed[0]:4.1f} m/s accel action {a:+.2f} (pre {pre:+5.2f}) "
                          f"Q1(accel -1..1) " + " ".join(f"{q:6.1f}" for q in q1)
                          + f" | argmax Q1 {ACCEL_GRID[q1.argmax()]:+.2f}, Q2 {ACCEL_GRID[q2.argmax()]:+.2f}")
                grads.append(slopes(model.policy, obs))
                action, _ = model.predict(obs, deterministic=True)
                obs, _, terminated, truncated, info = env.step(action)
                accel.append(float(np.asarray(action)[0, 0]))
                speed.append(float(uav._speed[0]))
                if terminated or truncated:
                    cause = info.get("episode_metrics", {}).get("end_cause", "?")
                    break
            g = np.array(grads)
            disagree = 100 * np.mean(np.sign(g[:, 0]) != np.sign(g[:, 1]))
            print(f"  seed {seed}: {cause:>13} after {len(accel):4d} steps; leader accel action mean "
                  f"{np.mean(accel):+.2f}, speed mean {np.mean(speed):4.1f} m/s, at the last step "
                  f"{speed[-1]:4.1f} m/s; median |dQ1/da_accel| {np.median(np.abs(g[:, 0])):.3f} (median Q1 "
                  f"{np.median(g[:, 2]):.1f}), the critics disagree on its sign in {disagree:.0f} % of steps")


if __name__ == "__main__":
    main()
