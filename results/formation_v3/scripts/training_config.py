"""The study's training configuration on this CPU: torch threads, and fp32 ``compile_losses`` against eager.

Builds PE-MADDPG and MADDPG from the zoo's v3 YAML entries (``hyperparams/<algo>.yml``, task
``urban_inspection_v3``), trains each ``--updates`` updates of real training (``learning_starts`` lowered to
``--learning-starts`` so that it starts soon), then, on the same model:

- **numbers**: one update from the same state (parameters, optimizer moments, RNG seeds) with the eager losses
  and with the ``torch.compile``d ones; the largest parameter difference after it;
- **speed**: ``--steps`` updates per measurement, interleaved ``--repeats`` times: eager at 1 thread, compiled
  at 1 thread, eager at 2 threads; the median wall ms per update and the ratios within the same run.

Prints the load average before and after; run it on an otherwise idle machine.

    python results/formation_v3/scripts/training_config.py --updates 1500 --steps 40 --repeats 3
"""

from __future__ import annotations

import argparse
import copy
import os
import time

import numpy as np
import torch as th
from stable_baselines3.common.logger import configure

from pemaddpg_zoo import registry
from pemaddpg_zoo.hyperparams import create_model, resolve_hyperparams
from sb3_pemaddpg.common.runtime import flush_denormals

ENV = "urban_inspection_v3"


def build(algo: str, learning_starts: int):
    hyperparams, _ = resolve_hyperparams(algo, ENV, overrides={"learning_starts": learning_starts})
    env = registry.make_vec_env_for(
        registry.get_algo(algo), registry.make_env_fn(ENV, hyperparams["env_kwargs"]), 1, seed=0
    )
    return create_model(algo, env, hyperparams, seed=0, device="cpu", verbose=0)


def use_losses(model, compiled: dict, mode: str) -> None:
    if mode == "eager":
        model._critic_loss_fn, model._actor_loss_fn = model._critic_loss, model._actor_loss
    else:
        model._critic_loss_fn, model._actor_loss_fn = compiled["critic"], compiled["actor"]


def snapshot(model) -> dict:
    return {
        "policy": copy.deepcopy(model.policy.state_dict()),
        "optimizers": [copy.deepcopy(o.state_dict()) for o in optimizers(model)],
        "n_updates": model._n_updates,
        # An update rewrites the sampled transitions' priorities: the same state includes the replay buffer.
        "buffer": copy.deepcopy(model.replay_buffer),
    }


def restore(model, state: dict) -> None:
    model.policy.load_state_dict(state["policy"])
    for optimizer, saved in zip(optimizers(model), state["optimizers"], strict=True):
        # load_state_dict keeps the given moment tensors (same dtype and device: no copy) and Adam then updates
        # them in place: without a copy, the saved state would move with every update made after a restore.
        optimizer.load_state_dict(copy.deepcopy(saved))
    model._n_updates = state["n_updates"]
    model.replay_buffer = copy.deepcopy(state["buffer"])


def optimizers(model) -> list:
    # The twin critic, when there is one, shares the critic's optimizer.
    return [m.optimizer for m in (model.actor, model.critic)]


def one_update(model, seed: int) -> dict:
    np.random.seed(seed)
    th.manual_seed(seed)
    model.train(gradient_steps=1, batch_size=model.batch_size)
    return {k: v.detach().clone() for k, v in model.policy.state_dict().items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--updates", type=int, default=1500)
    parser.add_argument("--learning-starts", type=int, default=500)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()}; torch {th.__version__}", flush=True)
    th.set_num_threads(1)
    for algo in ("pemaddpg", "maddpg"):
        model = build(algo, args.learning_starts)
        start = time.perf_counter()
        model.learn(args.learning_starts + args.updates)
        print(f"{algo}: {model._n_updates} updates of training in {time.perf_counter() - start:.0f} s", flush=True)
        model.set_logger(configure(None, []))
        compiled = {"critic": th.compile(model._critic_loss), "actor": th.compile(model._actor_loss)}
        with flush_denormals(model.flush_denormal):
            state = snapshot(model)
            use_losses(model, compiled, "compiled")
            start = time.perf_counter()
            one_update(model, 1)  # the cold compile
            restore(model, state)
            print(f"{algo}: cold compile and one update {time.perf_counter() - start:.0f} s", flush=True)
            use_losses(model, compiled, "eager")
            eager = one_update(model, 7)
            restore(model, state)
            use_losses(model, compiled, "compiled")
            comp = one_update(model, 7)
            restore(model, state)
            diff = max(float((eager[k] - comp[k]).abs().max()) for k in eager)
            scale = max(float(eager[k].abs().max()) for k in eager)
            print(
                f"{algo}: one update from the same state, eager vs compiled: max |param diff| {diff:.3g} "
                f"(largest |param| {scale:.3g})",
                flush=True,
            )
            times: dict[str, list[float]] = {"eager 1 thread": [], "compiled 1 thread": [], "eager 2 threads": []}
            for _ in range(args.repeats):
                for name in times:
                    use_losses(model, compiled, "compiled" if name.startswith("compiled") else "eager")
                    th.set_num_threads(2 if "2 threads" in name else 1)
                    model.train(gradient_steps=2, batch_size=model.batch_size)  # warm
                    wall = time.perf_counter()
                    model.train(gradient_steps=args.steps, batch_size=model.batch_size)
                    times[name].append(1000 * (time.perf_counter() - wall) / args.steps)
                    restore(model, state)
            th.set_num_threads(1)
        medians = {name: float(np.median(v)) for name, v in times.items()}
        base = medians["eager 1 thread"]
        for name, ms in medians.items():
            print(
                f"{algo}: {name:>18}: {ms:7.2f} ms/update  (eager 1 thread / this = {base / ms:.2f}x)  "
                f"all: {[round(t, 2) for t in times[name]]}",
                flush=True,
            )
    print(f"load average after: {os.getloadavg()}", flush=True)


if __name__ == "__main__":
    main()
