"""Benchmark: milliseconds per PE-MADDPG gradient step, batched agents vs a Python loop over agents.

Prints, for 3, 5 and 9 agents, batch 128, the attention and the MLP critic, at 1 and 2 torch threads:
the time of one ``PEMADDPG.train`` gradient step (all agents in one batched call), the time of the same
update written the usual way with a Python loop over per-agent networks, and their ratio, measured in
the same run (interleaved) since shared machines are noisy. The load average is printed beside them.

    python zoo/benchmarks/bench_train_step.py                 # the full table
    python zoo/benchmarks/bench_train_step.py --agents 3 --threads 1 --steps 50
    python zoo/benchmarks/bench_train_step.py --after-updates 1500 --threads 1   # what a long run sees (see below)

``--after-updates N`` measures what users see after the start: PE-MADDPG and MADDPG train N updates of
real training on the urban task (3 agents, 105 observations each), then one update is timed (wall and CPU
time) inside ``learn()``'s settings (denormals flushed); fresh optimizers, as in the table, never show the
denormal slowdown that Adam's decaying moments bring after ~800 updates. ``--profile`` then prints torch's
profiler table of ``--steps`` more updates (self CPU time per op and input shape): where the time goes.

    python zoo/benchmarks/bench_train_step.py --after-updates 1500 --threads 1 --steps 50 --profile
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import numpy as np
import torch as th
from stable_baselines3.common.logger import configure
from torch import nn

from sb3_pemaddpg import PEMADDPG
from sb3_pemaddpg.common.buffers import MultiAgentReplayBuffer


def build_model(n_agents: int, obs_dim: int, act_dim: int, critic: str, batch_size: int) -> PEMADDPG:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from sb3_pemaddpg.common.env_adapter import ParallelEnvToGymEnv
    from sb3_pemaddpg.common.probe_envs import TargetActionProbe

    probe = TargetActionProbe(n_agents=n_agents, obs_dim=obs_dim, act_dim=act_dim)
    env = DummyVecEnv([lambda: ParallelEnvToGymEnv(probe)])
    policy = "AttentionPolicy" if critic == "attention" else "MlpPolicy"
    model = PEMADDPG(policy, env, batch_size=batch_size, buffer_size=10_000, seed=0, device="cpu")
    model.set_logger(configure(None, []))
    fill_buffer(model.replay_buffer, n_agents, obs_dim, act_dim, 5_000)
    return model


def fill_buffer(buffer: MultiAgentReplayBuffer, n_agents: int, obs_dim: int, act_dim: int, n: int) -> None:
    rng = np.random.default_rng(0)
    for _ in range(n):
        obs = rng.uniform(-1, 1, (1, n_agents, obs_dim)).astype(np.float32)
        buffer.add(
            obs,
            obs,
            rng.uniform(-1, 1, (1, n_agents, act_dim)),
            np.zeros(1),
            np.zeros(1),
            [{"agent_rewards": rng.normal(size=n_agents).astype(np.float32)}],
        )


def _mlp(in_dim: int, out_dim: int, hidden: int = 256, out_act: type[nn.Module] | None = None) -> nn.Sequential:
    layers = [nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, out_dim)]
    return nn.Sequential(*layers, *([out_act()] if out_act else []))


class LoopMADDPG:
    """The textbook update: one actor, critic and target pair per agent, a Python loop over agents."""

    def __init__(self, n_agents: int, obs_dim: int, act_dim: int, critic: str, embed_dim: int = 128, n_heads: int = 4):
        self.n, self.critic_type = n_agents, critic
        self.actors = [_mlp(obs_dim, act_dim, out_act=nn.Tanh) for _ in range(n_agents)]
        if critic == "attention":
            self.embed = nn.Sequential(nn.Linear(obs_dim + act_dim, embed_dim), nn.ReLU())
            self.attention = nn.MultiheadAttention(embed_dim, n_heads, batch_first=True)
            self.critics = [_mlp(2 * embed_dim, 1) for _ in range(n_agents)]
            shared = [*self.embed.parameters(), *self.attention.parameters()]
        else:
            self.embed = self.attention = None
            self.critics = [_mlp(n_agents * (obs_dim + act_dim), 1) for _ in range(n_agents)]
            shared = []
        import copy

        self.target_actors = [copy.deepcopy(a) for a in self.actors]
        self.target_critics = copy.deepcopy((self.critics, self.embed, self.attention))
        self.actor_opts = [th.optim.Adam(a.parameters(), lr=1e-4) for a in self.actors]
        self.critic_opts = [th.optim.Adam([*c.parameters(), *shared], lr=2e-4) for c in self.critics]

    def q(self, critics, embed, attention, i: int, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        if self.critic_type == "mlp":
            return critics[i](th.cat([obs.flatten(1), actions.flatten(1)], dim=1))
        e = embed(th.cat([obs, actions], dim=-1))
        others = [j for j in range(self.n) if j != i]
        context, _ = attention(e[:, i : i + 1], e[:, others], e[:, others])
        return critics[i](th.cat([e[:, i], context[:, 0]], dim=-1))

    def train_step(self, obs, actions, rewards, next_obs, dones, tau=0.005, gamma=0.95) -> None:
        target_critics, target_embed, target_attention = self.target_critics
        with th.no_grad():
            next_actions = th.stack([self.target_actors[j](next_obs[:, j]) for j in range(self.n)], dim=1)
        for i in range(self.n):
            with th.no_grad():
                q_next = self.q(target_critics, target_embed, target_attention, i, next_obs, next_actions)
                y = rewards[:, i : i + 1] + gamma * (1 - dones) * q_next
            loss = ((self.q(self.critics, self.embed, self.attention, i, obs, actions) - y) ** 2).mean()
            self.critic_opts[i].zero_grad()
            loss.backward()
            self.critic_opts[i].step()
            replaced = actions.clone()
            replaced[:, i] = self.actors[i](obs[:, i])
            actor_loss = -self.q(self.critics, self.embed, self.attention, i, obs, replaced).mean()
            self.actor_opts[i].zero_grad()
            actor_loss.backward()
            self.actor_opts[i].step()
        with th.no_grad():
            for online, target in zip(self.actors, self.target_actors):
                for p, tp in zip(online.parameters(), target.parameters()):
                    tp.lerp_(p, tau)
            for online, target in zip(self.critics, target_critics):
                for p, tp in zip(online.parameters(), target.parameters()):
                    tp.lerp_(p, tau)


def time_ms(fn, steps: int) -> float:
    fn()  # warm-up
    start = time.perf_counter()
    for _ in range(steps):
        fn()
    return 1000 * (time.perf_counter() - start) / steps


def cpu_time_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def after_updates(
    n_updates: int, steps: int, repeats: int, precision: str | None, compile_losses: bool, profile: bool = False
) -> None:
    """
    Time one update of PE-MADDPG and MADDPG after ``n_updates`` updates of real training on the urban task;
    with ``profile``, print the profiler's table of ``steps`` more updates.
    """
    from sb3_pemaddpg import MADDPG
    from sb3_pemaddpg.common.runtime import flush_denormals
    from urban_uav import urban_inspection_v0

    extra = {"precision": precision} if precision else {}
    if compile_losses:
        extra["compile_losses"] = True
    print(f"{'algo':>9} {'updates':>7} {'wall ms':>8} {'cpu ms':>7}  {extra or 'defaults'}")
    for algo in (PEMADDPG, MADDPG):
        model = algo(urban_inspection_v0.parallel_env(), seed=0, device="cpu", **extra)
        model.learn(n_updates + model.learning_starts)
        model.set_logger(configure(None, []))
        walls, cpus = [], []
        with flush_denormals(model.flush_denormal):
            for _ in range(repeats):
                wall, cpu = time.perf_counter(), cpu_time_s()
                model.train(gradient_steps=steps, batch_size=model.batch_size)
                walls.append(1000 * (time.perf_counter() - wall) / steps)
                cpus.append(1000 * (cpu_time_s() - cpu) / steps)
        name = algo.__name__
        print(f"{name:>9} {model._n_updates:>7} {np.median(walls):>8.2f} {np.median(cpus):>7.2f}", flush=True)
        if profile:
            from torch.profiler import ProfilerActivity
            from torch.profiler import profile as torch_profile

            with (
                flush_denormals(model.flush_denormal),
                torch_profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof,
            ):
                model.train(gradient_steps=steps, batch_size=model.batch_size)
            table = prof.key_averages(group_by_input_shape=True).table(
                sort_by="self_cpu_time_total", row_limit=25, max_name_column_width=24, max_shapes_column_width=70
            )
            print(f"{name}: {steps} updates profiled\n{table}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agents", type=int, nargs="+", default=[3, 5, 9])
    parser.add_argument("--critics", nargs="+", default=["attention", "mlp"], choices=["attention", "mlp"])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--obs-dim", type=int, default=105, help="one agent's observation width (urban task: 105)")
    parser.add_argument("--batch-size", type=int, default=128)
    parser.add_argument("--steps", type=int, default=30, help="timed gradient steps per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repeats; the median is reported")
    parser.add_argument("--after-updates", type=int, default=0, help="time after this many real training updates")
    parser.add_argument("--precision", choices=["fp32", "bf16"], default=None, help="with --after-updates")
    parser.add_argument("--compile", action="store_true", help="with --after-updates: torch.compile the losses")
    parser.add_argument("--profile", action="store_true", help="with --after-updates: torch profiler table")
    args = parser.parse_args()
    act_dim = 3
    print(f"load average (1, 5, 15 min): {os.getloadavg()}; torch {th.__version__}; cpus {os.cpu_count()}")
    if args.after_updates:
        th.set_num_threads(args.threads[0])
        after_updates(args.after_updates, args.steps, args.repeats, args.precision, args.compile, args.profile)
        print(f"load average after: {os.getloadavg()}")
        return
    print(f"{'threads':>7} {'agents':>6} {'critic':>9} {'batched ms':>10} {'loop ms':>8} {'loop/batched':>12}")
    for threads in args.threads:
        th.set_num_threads(threads)
        for n_agents in args.agents:
            for critic in args.critics:
                model = build_model(n_agents, args.obs_dim, act_dim, critic, args.batch_size)
                loop = LoopMADDPG(n_agents, args.obs_dim, act_dim, critic)
                data = model.replay_buffer.sample(args.batch_size)
                batch = (data.observations, data.actions, data.rewards, data.next_observations, data.dones)
                batched, looped = [], []
                for _ in range(args.repeats):
                    batched.append(
                        time_ms(lambda m=model: m.train(gradient_steps=1, batch_size=args.batch_size), args.steps)
                    )
                    looped.append(time_ms(lambda b=batch, lp=loop: lp.train_step(*b), args.steps))
                b, lp = float(np.median(batched)), float(np.median(looped))
                print(f"{threads:>7} {n_agents:>6} {critic:>9} {b:>10.2f} {lp:>8.2f} {lp / b:>12.2f}", flush=True)
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
