"""Where the eager-vs-compiled difference of one update comes from (``training_config/README.md``'s open point).

From one saved state (parameters, Adam moments, replay buffer, seeds) this makes one update three times: eager,
eager again, compiled. For each parameter tensor it reports the largest difference of the update (compiled minus
eager), in units of the optimizer's learning rate, and, at that element, the two gradients and Adam's second
moment before the step. Adam divides the step by the root of its second moment, so an element whose gradients
have been near zero gets a step of order ``lr`` from a round-off-sized gradient: if the largest differences sit
on such elements, they are float32 round-off amplified by Adam, not a different loss.

    python results/formation_v3/scripts/compile_difference.py --algo pemaddpg --updates 300
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import torch as th
from stable_baselines3.common.logger import configure

sys.path.insert(0, str(Path(__file__).resolve().parent))
from training_config import build, one_update, optimizers, restore, snapshot, use_losses

from sb3_pemaddpg.common.runtime import flush_denormals


def update_and_grads(model, seed: int, first_moment_before: dict) -> tuple[dict, dict]:
    """One update; the parameters after it and, by parameter id, the gradient each optimizer stepped with.

    The gradient is read back from Adam's first moment, ``m = beta1 m' + (1 - beta1) g``: ``p.grad`` after an
    update can hold a later backward's gradient (the actor loss backpropagates through the critic).
    """
    after = one_update(model, seed)
    grads = {}
    for optimizer in optimizers(model):
        beta1 = optimizer.param_groups[0]["betas"][0]
        for p, s in optimizer.state.items():
            grads[id(p)] = (s["exp_avg"] - beta1 * first_moment_before[id(p)]) / (1 - beta1)
    return after, grads


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algo", default="pemaddpg")
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--learning-starts", type=int, default=500)
    parser.add_argument("--top", type=int, default=8, help="parameter tensors to list, largest difference first")
    parser.add_argument(
        "--fallback-random",
        action="store_true",
        help="compiled code draws its random numbers (the target policy smoothing) with eager's generator "
        "(torch._inductor.config.fallback_random), so that both updates see the same noise",
    )
    args = parser.parse_args()
    if args.fallback_random:
        import torch._inductor.config

        torch._inductor.config.fallback_random = True
    print(f"load average before: {os.getloadavg()}; torch {th.__version__}", flush=True)
    th.set_num_threads(1)
    model = build(args.algo, args.learning_starts)
    model.learn(args.learning_starts + args.updates)
    model.set_logger(configure(None, []))
    compiled = {"critic": th.compile(model._critic_loss), "actor": th.compile(model._actor_loss)}
    # The Adam state of each parameter before the update, and each parameter's learning rate.
    adam, lr = {}, {}
    for optimizer in optimizers(model):
        for group in optimizer.param_groups:
            for p in group["params"]:
                lr[id(p)] = group["lr"]
    with flush_denormals(model.flush_denormal):
        state = snapshot(model)
        use_losses(model, compiled, "compiled")
        one_update(model, 1)  # the cold compile
        restore(model, state)
        first_moment = {}
        for optimizer in optimizers(model):
            for p, s in optimizer.state.items():
                adam[id(p)] = s["exp_avg_sq"].detach().clone()
                first_moment[id(p)] = s["exp_avg"].detach().clone()
        before = {k: v.detach().clone() for k, v in model.policy.state_dict().items()}
        use_losses(model, compiled, "eager")
        eager, eager_grads = update_and_grads(model, 7, first_moment)
        restore(model, state)
        eager2, _ = update_and_grads(model, 7, first_moment)
        restore(model, state)
        use_losses(model, compiled, "compiled")
        comp, comp_grads = update_and_grads(model, 7, first_moment)
        restore(model, state)
    repeat = max(float((eager[k] - eager2[k]).abs().max()) for k in eager)
    print(f"{args.algo} (fallback_random={args.fallback_random}): eager twice from the same state: max |param diff| {repeat:.3g}")
    rows = []
    for name, p in model.policy.named_parameters():
        if id(p) not in lr:
            continue
        step_eager, step_comp = eager[name] - before[name], comp[name] - before[name]
        diff = (step_comp - step_eager).abs()
        i = int(diff.argmax())
        g_eager, g_comp = eager_grads[id(p)], comp_grads[id(p)]
        grad_gap = float((g_comp - g_eager).abs().max())
        grad_scale = float(g_eager.abs().max())
        rows.append(
            (
                float(diff.flatten()[i]) / lr[id(p)],
                name,
                float(step_eager.flatten()[i]) / lr[id(p)],
                float(step_comp.flatten()[i]) / lr[id(p)],
                float(g_eager.flatten()[i]),
                float(g_comp.flatten()[i]),
                float(adam[id(p)].flatten()[i].sqrt()),
                float(adam[id(p)].sqrt().median()),
                grad_gap / max(grad_scale, 1e-30),
            )
        )
    rows.sort(reverse=True)
    print(
        "largest |step diff| / lr per parameter tensor; at that element: the steps / lr (eager, compiled), the gradients "
        "(eager, compiled), sqrt(Adam v) there and its median over the tensor; the tensor's max |grad diff| / max |grad|"
    )
    for diff_lr, name, se, sc, ge, gc, root_v, root_v_median, grad_rel in rows[: args.top]:
        print(
            f"  {name:60s} {diff_lr:7.3f}  steps {se:+.3f} {sc:+.3f}  grads {ge:+.3e} {gc:+.3e}  "
            f"sqrt(v) {root_v:.2e} (median {root_v_median:.2e})  grad gap {grad_rel:.1e}"
        )
    total = sum(r[0] for r in rows)
    print(f"{len(rows)} parameter tensors; sum of their largest |step diff| / lr: {total:.2f}")
    print(f"load average after: {os.getloadavg()}", flush=True)


if __name__ == "__main__":
    main()
