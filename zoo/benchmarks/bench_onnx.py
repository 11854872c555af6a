"""Microseconds per single-observation ``predict``: the exported ONNX actors on ONNX Runtime against the torch model.

Usage::

    python zoo/benchmarks/bench_onnx.py                                  # the default task's network, untrained weights
    python zoo/benchmarks/bench_onnx.py --model results/pemaddpg.zip     # a trained model (full or policy-only zip)
    python zoo/benchmarks/bench_onnx.py --rounds 30 --calls 2000

One thread each (ONNX Runtime ``intra_op_num_threads=1``, ``torch.set_num_threads(1)``), one observation per
call (batch 1, what a flight computer does each control step). Timed, interleaved in rounds so that a change
of the machine's load hits every row alike. Each call is timed alone; each row gives the median, the 90th
percentile and the mean over all calls (on a busy machine the median is the latency, the mean adds the time
other processes took the core):

- ``onnx agent``: ``OnnxPolicy.predict`` of one agent's file on that agent's observation ``(obs_dim,)``
- ``onnx agent (session.run)``: the same file through ``InferenceSession.run`` alone (no input checks)
- ``onnx joint``: ``OnnxPolicy.predict`` of the joint file on the stacked ``(n_agents, obs_dim)``
- ``torch model.predict``: ``model.predict(stacked, deterministic=True)``, every agent's actor (SB3's path)
- ``torch actor forward``: the actors' forward alone under ``torch.inference_mode``

Also prints the file sizes and the load average (before and after): numbers on a loaded machine are slower.
The weights do not change the timings (untrained ones are used unless ``--model`` is given).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch as th

from pemaddpg_zoo import registry, runs
from sb3_pemaddpg import PEMADDPG, OnnxPolicy, export_onnx


def time_calls(call: Callable[[], object], n_calls: int) -> np.ndarray:
    """Microseconds of each of ``n_calls`` calls of ``call`` (timed one by one: a call that the scheduler
    interrupted for another process shows as an outlier instead of raising a mean)."""
    times = np.empty(n_calls)
    for i in range(n_calls):
        start = time.perf_counter()
        call()
        times[i] = time.perf_counter() - start
    return 1e6 * times


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", type=str, default="urban_inspection_v1", help="env id (the default task)")
    parser.add_argument("--model", type=str, default=None, help="a trained model .zip (default: untrained)")
    parser.add_argument("--algo", type=str, default="pemaddpg", help="the algo of --model")
    parser.add_argument("--net-arch", type=int, nargs="+", default=[256, 256], help="actor widths (no --model)")
    parser.add_argument("--agent", type=str, default=None, help="the agent of the per-agent file (default: first)")
    parser.add_argument("--rounds", type=int, default=20, help="interleaved timing rounds")
    parser.add_argument("--calls", type=int, default=1000, help="calls per row and round")
    parser.add_argument("-o", "--output-dir", type=str, default=None, help="keep the .onnx files here")
    args = parser.parse_args(argv)

    th.set_num_threads(1)
    env_fn = registry.make_env_fn(args.env)
    if args.model:
        model = runs.load_model_file(args.model, args.algo, device="cpu")
    else:
        model = PEMADDPG(env_fn(), buffer_size=1, seed=0, device="cpu", policy_kwargs=dict(net_arch=args.net_arch))
    agent = args.agent or model.agent_ids[0]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.output_dir or tmp)
        agent_path = export_onnx(model, folder / f"{agent}.onnx", agent=agent)
        joint_path = export_onnx(model, folder / "joint.onnx")
        model_path = folder / "model.zip"
        model.save(model_path)
        sizes = {path.name: path.stat().st_size for path in (agent_path, joint_path, model_path)}
        alone, joint = OnnxPolicy(agent_path, intra_op_num_threads=1), OnnxPolicy(joint_path, intra_op_num_threads=1)

    env = env_fn()
    observations, _ = env.reset(seed=0)
    env.close()
    stacked = np.stack([observations[a] for a in model.agent_ids]).astype(np.float32)
    own = observations[agent].astype(np.float32)
    feed = {"observations": own[None]}
    actor = model.policy.actor
    stacked_tensor = th.as_tensor(stacked[None])

    def actor_forward() -> th.Tensor:
        with th.inference_mode():
            return actor(stacked_tensor)

    rows: dict[str, Callable[[], object]] = {
        f"onnx agent ({agent})": lambda: alone.predict(own),
        "onnx agent (session.run)": lambda: alone.session.run(None, feed),
        "onnx joint": lambda: joint.predict(stacked),
        "torch model.predict": lambda: model.predict(stacked, deterministic=True),
        "torch actor forward": actor_forward,
    }
    np.testing.assert_allclose(alone.predict(own)[0], model.predict(stacked, deterministic=True)[0][0], atol=1e-5)
    load_before = os.getloadavg()
    for call in rows.values():  # warm-up
        time_calls(call, max(args.calls // 10, 10))
    samples: dict[str, list[np.ndarray]] = {name: [] for name in rows}
    for _ in range(args.rounds):
        for name, call in rows.items():
            samples[name].append(time_calls(call, args.calls))
    load_after = os.getloadavg()

    widths = "x".join(map(str, model.policy.net_arch if args.model else args.net_arch))
    n_agents, obs_dim = model.observation_space.shape
    print(
        f"{args.env}: {n_agents} agents, obs {obs_dim}, actor {widths}, one thread, batch 1, "
        f"{args.rounds} rounds x {args.calls} calls"
    )
    results = {}
    for name, rounds in samples.items():
        times = np.concatenate(rounds)
        results[name] = float(np.median(times))
        print(
            f"  {name:28s} median {results[name]:7.1f} us per predict (p90 {np.percentile(times, 90):7.1f}, "
            f"mean {times.mean():7.1f})"
        )
    print("  files: " + ", ".join(f"{name} {size / 1e3:.1f} kB" for name, size in sizes.items()))
    print(
        f"  load average (1, 5, 15 min): before {tuple(round(x, 2) for x in load_before)}, "
        f"after {tuple(round(x, 2) for x in load_after)} on {os.cpu_count()} cores"
    )
    return results


if __name__ == "__main__":
    main()
