"""Write a run's trained actors as standalone ONNX policies (``sb3_pemaddpg.export_onnx``): the file that goes
onto a UAV, or one joint file of every agent's actor for simulation and evaluation.

Usage::

    python zoo/export.py --algo pemaddpg --env urban_inspection_v1 -f logs -o team.onnx   # all agents: <run>/export/
    python zoo/export.py --algo pemaddpg --env urban_inspection_v1 -f logs --exp-id 2 --agent leader -o leader.onnx
    python zoo/export.py --model results/pemaddpg.zip --agent follower_0 -o follower_0.onnx  # logs/export/
    python zoo/export.py --algo pemaddpg -f logs -o logs/team.onnx       # a path with a folder: as given
    python zoo/evaluate.py --onnx logs/team.onnx -n 100                  # fly the joint file, no torch model

The run is found as ``zoo/evaluate.py`` finds it (latest run, or ``--exp-id`` / ``--run-dir``; ``--load-best``).
``-o`` with a folder in it (``logs/team.onnx``, ``./team.onnx``, an absolute path) is written as given; a bare
file name goes under ``<run>/export/`` (the run it came from) or, for ``--model``, ``<folder>/export/``
(``<folder>``: ``-f``, default ``logs``), never into the current folder; ``.onnx`` is added when missing. The
file written is printed (``wrote <path>``, ``overwrote <path>`` when it existed). The file records the algo, env
and env settings (``extra`` of its ``sb3_pemaddpg`` metadata), so that ``evaluate.py --onnx`` flies the task it
was trained on. A run's ``vecnormalize.pkl`` (rl-zoo's layout: in the run folder or its ``<env>/`` subfolder),
if any, is baked in. Needs the ``[deploy]`` extra.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from pemaddpg_zoo import commandline, registry, runs
from pemaddpg_zoo.registry import env_name, get_algo
from sb3_pemaddpg import PEMADDPG, export_onnx


def _vec_normalize_file(run_dir: Path | None, env_id: str) -> Path | None:
    """The run's saved ``VecNormalize`` statistics (rl-zoo's file names), or ``None``."""
    if run_dir is None:
        return None
    for candidate in (
        run_dir / env_id / "vecnormalize.pkl",
        run_dir / env_name(env_id) / "vecnormalize.pkl",
        run_dir / "vecnormalize.pkl",
    ):
        if candidate.is_file():
            return candidate
    return None


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", type=str, default="pemaddpg", help="a stacked algorithm: pemaddpg, maddpg*")
    runs.add_run_arguments(parser, default_env=registry.DEFAULT_ENV)
    parser.add_argument(
        "--model",
        type=str,
        default=None,
        help="a model .zip itself (e.g. a policy-only zip of zoo/export_policy.py) instead of a run",
    )
    parser.add_argument("--agent", type=str, default=None, help="export this agent's actor alone (default: all agents)")
    parser.add_argument(
        "-o",
        "--output",
        type=str,
        required=True,
        help=f"the .onnx file to write: a path with a folder as given, a bare file name under "
        f"<run>/{commandline.EXPORT_DIR}/ (--model: <folder>/{commandline.EXPORT_DIR}/)",
    )
    args = parser.parse_args(argv)

    run_dir, env_kwargs, source = None, {}, {}
    if args.model:
        info = runs.read_policy_only_info(args.model) or {}
        args.algo = info.get("algo", args.algo)
        runs.settle_env(args, info.get("env"), args.model)
        env_kwargs = info.get("env_kwargs") or {}
        source = {"model": str(args.model), **{k: info[k] for k in ("run_dir", "label") if k in info}}
    if not issubclass(get_algo(args.algo).cls, PEMADDPG):
        raise ValueError(
            f"--algo {args.algo} trains a shared agents-as-envs policy; ONNX export takes the decentralized actors "
            "of the stacked algorithms (pemaddpg, maddpg and its variants)."
        )
    if args.model:
        model = runs.load_model_file(args.model, args.algo, device="cpu")
    else:
        trained = runs.load_trained_run(args, "cpu")
        run_dir, model, config = trained.run_dir, trained.model, trained.config
        env_kwargs = config.get("env_kwargs") or {}
        source = {
            "run_dir": str(run_dir),
            "model": trained.model_name,
            "seed": config.get("seed"),
            "git_commit": config.get("git_commit"),
        }
    extra: dict[str, Any] = {"algo": args.algo, "env": args.env, "env_kwargs": env_kwargs, **source}
    vec_normalize = _vec_normalize_file(run_dir, args.env)
    output = commandline.output_path(args.output, run_dir if run_dir is not None else Path(args.folder), ".onnx")
    how = commandline.written_how(output)
    path = export_onnx(model, output, agent=args.agent, vec_normalize=vec_normalize, metadata=extra)
    what = f"agent {args.agent!r}'s actor" if args.agent else f"the actors of {model.agent_ids}"
    normalized = f", observation normalization of {vec_normalize} baked in" if vec_normalize else ""
    print(f"Exported {what} ({path.stat().st_size / 1e3:.1f} kB){normalized}")
    print(f"{how} {path}")
    return path
