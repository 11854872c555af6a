"""What limits learning from scratch, measured on a trained model: the critics' bias and the actors' saturation.

Plays the model's deterministic policy on the 20 validation seeds of the study and compares, per agent and
step, the critic's Q_i(o, mu(o)) with the discounted return that actually followed (Monte Carlo, gamma of the
model; a timed-out episode is cut at its end, which biases the return low by at most gamma^k of the rest).
Also prints the share of actor pre-activations beyond +-3 (tanh' < 0.01) and the end causes.

    python results/learning_v1/scripts/critic_bias.py --algo pemaddpg --model <run>/model.zip
"""

from __future__ import annotations

import argparse
import collections

import numpy as np
import torch as th

from pemaddpg_zoo import runs
from sb3_pemaddpg import MADDPG, PEMADDPG
from sb3_pemaddpg.env_adapter import ParallelEnvToGymEnv
from urban_uav import urban_inspection_v1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", choices=["pemaddpg", "maddpg"], required=True)
    parser.add_argument("--model", required=True)
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    th.set_num_threads(1)
    model = (PEMADDPG if args.algo == "pemaddpg" else MADDPG).load(args.model, device="cpu")
    env = ParallelEnvToGymEnv(urban_inspection_v1.parallel_env(max_steps=1000))
    gamma = model.gamma
    q_all, g_all, pre_all, ends = [], [], [], collections.Counter()
    for seed in runs.validation_seeds(args.episodes):
        obs, _ = env.reset(seed=seed)
        observations, actions, rewards, done, info = [], [], [], False, {}
        while not done:
            with th.no_grad():
                scaled = model.actor(th.as_tensor(obs[None], dtype=th.float32))[0].numpy()
            observations.append(obs)
            actions.append(scaled)
            obs, _, terminated, truncated, info = env.step(model.policy.unscale_action(scaled))
            rewards.append(info["agent_rewards"])
            done = terminated or truncated
        end = info["episode_metrics"]
        ends[end.get("end_detail") or end["end_cause"]] += 1
        rewards = np.array(rewards)  # (T, n_agents)
        returns = np.zeros_like(rewards)
        running = np.zeros(rewards.shape[1])
        for t in range(len(rewards) - 1, -1, -1):
            running = rewards[t] + gamma * running
            returns[t] = running
        o = th.as_tensor(np.array(observations), dtype=th.float32)
        a = th.as_tensor(np.array(actions), dtype=th.float32)
        with th.no_grad():
            q_all.append(model.critic(o, a).numpy())
            pre_all.append(model.actor.pre_activation(o).numpy())
        g_all.append(returns)
    q, g = np.concatenate(q_all), np.concatenate(g_all)
    print(f"{args.model}: {len(q)} steps over {args.episodes} validation episodes, gamma {gamma}")
    print("end causes:", dict(ends))
    for i in range(q.shape[1]):
        corr = np.corrcoef(q[:, i], g[:, i])[0, 1]
        print(
            f"agent {i}: mean Q {q[:, i].mean():8.2f}  mean return {g[:, i].mean():8.2f}  "
            f"bias {q[:, i].mean() - g[:, i].mean():+8.2f}  mean |Q - G| {np.abs(q[:, i] - g[:, i]).mean():7.2f}  "
            f"corr(Q, G) {corr:+.2f}"
        )
    pre = np.concatenate(pre_all)
    print("share of actor pre-activations beyond +-3, per action:", (np.abs(pre) > 3).mean(axis=(0, 1)).round(3))


if __name__ == "__main__":
    main()
