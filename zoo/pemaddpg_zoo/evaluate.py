"""Evaluate a trained run (or the scripted planner) on a fixed block of seeds, rl-zoo's ``enjoy`` for the
paper's metrics.

rl_zoo3's ``enjoy`` reports rewards of unseeded episodes only.

Usage::

    python zoo/evaluate.py --algo pemaddpg --env urban_inspection_v2 -f logs            # latest run, 100 episodes
    python zoo/evaluate.py --algo pemaddpg -f logs --exp-id 2 --load-best --render 3 --gif
    python zoo/evaluate.py --algo pemaddpg -f logs --load-checkpoint 60000 --output-dir logs/at_60k  # --save-freq
    python zoo/evaluate.py --algo pemaddpg -f logs --select-checkpoint MCR --output-dir logs/best_mcr  # --save-freq
    python zoo/evaluate.py --algo scripted --env urban_inspection_v2 -f logs
    python zoo/evaluate.py --algo pemaddpg --env urban_inspection_v1 -f logs --paired-with planner
    python zoo/evaluate.py --model results/pemaddpg.policy.zip   # a policy file of zoo/export_policy.py
    python zoo/evaluate.py --onnx results/pemaddpg.onnx          # the joint ONNX file of zoo/export.py, no torch model
    python zoo/evaluate.py --algo pemaddpg -f logs --split test --output-dir logs/test  # the final test, logged

Every algorithm plays the same episodes: episode ``k`` resets a fresh env with the ``k``-th seed of the
``--split`` block (``seeds.py``): ``dev`` (default, the 100 seeds ``runs.EVAL_SEEDS`` that every result so far
was read on), ``validation`` (the seeds of the learning curves and model selection) or ``test`` (kept for the
final test: every use appends a line to ``test_split_uses.jsonl`` in the run folder, or in the output dir
without one). Actions are deterministic. The env settings are the run's (its ``config.yml``), with
``--env-kwargs`` merged over them. Writes ``eval_metrics.json`` ({"aggregate", "episodes", "algo", "env",
"n_episodes", "model", "selected" (``--select-checkpoint``: the snapshot's steps and validation value), "split",
"seeds", ...}; NaN written as null) and ``eval_episodes.csv`` (a ``split`` column first) to the output dir, and
PNG/GIF trajectories with ``--render``. The output dir is ``--output-dir``, else the run folder (a run named by
``-f``/``--exp-id`` or ``--run-dir``: the run's own record), ``<folder>/scripted/<env>_eval`` for the planner,
``<folder>/evaluations/<model file name without .zip>/`` for ``--model`` and ``<folder>/evaluations/onnx_<name>/``
for ``--onnx`` (``<folder>``: ``-f``, default ``logs``); nothing is written beside a model file. A render run
without ``--output-dir`` writes ``eval_metrics_render.json`` and ``eval_episodes_render.csv``, so that a run's
100-episode results stay. Every file written is printed on its own line (``wrote <path>``, ``overwrote <path>``
when it existed, ``appended to <path>`` for the test-split log); ``-P`` (or a terminal) shows a progress bar.
The summary shows the end causes and BVR beside OAR; ``--paired-with planner`` also flies the scripted
planner on the same seeds and compares FT, FD and EP on the seeds where both succeeded (``"paired"`` in
``eval_metrics.json``). The model ``.zip`` is a pickle: evaluate only runs you trust.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from pemaddpg_zoo import commandline, episodes, model_files, registry, runs, seeds, snapshots
from pemaddpg_zoo.episodes import aggregate, format_metrics
from pemaddpg_zoo.hyperparams import StoreDict
from pemaddpg_zoo.registry import env_name, get_algo, make_env_fn

SCRIPTED = "scripted"
#: ``--paired-with`` references: name -> how to build it from the env factory.
PAIRED_REFERENCES = {"planner": registry.scripted_planner}
#: Every evaluation on the test seeds appends a line here (:func:`log_test_use`), so that a reader can tell how
#: often, on which model and code, the test set was looked at.
TEST_USES_FILE = "test_split_uses.jsonl"
#: Where, under the log folder (``-f``, default ``logs``), a model file's evaluation goes without ``--output-dir``:
#: ``<folder>/evaluations/<model file name without .zip>/``, ``<folder>/evaluations/onnx_<name>/`` for ``--onnx``.
EVALUATIONS_DIR = "evaluations"
#: The suffix of a render run's result files in a folder it was not given (``--render`` without ``--output-dir``):
#: ``eval_metrics_render.json`` beside a run's 100-episode ``eval_metrics.json``, not over it.
RENDER_SUFFIX = "_render"


def json_safe(obj: Any) -> Any:
    """``obj`` with NaN and infinities as None: JSON has no NaN, so that any JSON reader loads the file."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


def model_output_dir(folder: str | Path, model_file: str | Path, onnx: bool = False) -> Path:
    """
    The default output dir of a model file's evaluation: under the log folder, never beside the model.

    :param folder: the log folder (``-f``, default ``logs``)
    :param model_file: the ``--model`` zip or the ``--onnx`` file
    :param onnx: an ONNX file (its folder is ``onnx_<name>``, apart from the torch model's of the same name)
    :return: ``<folder>/evaluations/<name without .zip>`` or ``<folder>/evaluations/onnx_<name without .onnx>``
    """
    name = Path(model_file).name
    name = f"onnx_{Path(name).stem}" if onnx else name.removesuffix(".zip")
    return Path(folder) / EVALUATIONS_DIR / name


def evaluate(args: argparse.Namespace) -> dict[str, Any]:
    """
    Play ``args.n_episodes`` evaluation episodes and write the results.

    :param args: the parsed command line (:func:`parse_args`)
    :return: the contents of ``eval_metrics.json`` plus ``output_dir``
    """
    commandline.set_num_threads(args.num_threads)
    block = seeds.evaluation_block(args.split)
    if not 1 <= args.n_episodes <= block.size:
        raise ValueError(f"-n must be in [1, {block.size}] (the {block.describe()}), got {args.n_episodes}.")
    episode_seeds = block.seeds(args.n_episodes)
    env_kwargs = dict(args.env_kwargs or {})
    run_dir, model_file, model_name, selected = None, None, None, None
    if args.onnx and args.model:
        raise ValueError("Give --onnx or --model, not both.")
    if args.onnx:
        # The exported actors on ONNX Runtime; zoo/export.py recorded the algo, task and settings in the file.
        from sb3_pemaddpg.deploy.onnx_policy import OnnxPolicy

        agent, spec, model_file = OnnxPolicy(args.onnx), None, Path(args.onnx)
        if not agent.is_joint:
            raise ValueError(
                f"{args.onnx} holds agent {agent.agent!r}'s actor alone; evaluation flies every agent: export the "
                "joint file (zoo/export.py without --agent)."
            )
        info = agent.metadata.get("extra") or {}
        args.algo = info.get("algo", args.algo)
        runs.settle_env(args, info.get("env"), args.onnx)
        env_kwargs = {**(info.get("env_kwargs") or {}), **env_kwargs}
        env_fn = make_env_fn(args.env, env_kwargs)
        check_env = env_fn()
        env_agents = list(check_env.possible_agents)
        check_env.close()
        if env_agents != agent.agent_ids:
            raise ValueError(f"{args.onnx} was exported for agents {agent.agent_ids}; {args.env} has {env_agents}.")
        output_dir = Path(args.output_dir or model_output_dir(args.folder, model_file, onnx=True))
    elif args.model:
        info = model_files.read_model_file_info(args.model) or {}
        # A policy file (or older policy-only zip) knows its algo, task and settings; the flags name them for a
        # plain SB3 zip.
        args.algo = info.get("algo", args.algo)
        runs.settle_env(args, info.get("env"), args.model)
        env_kwargs = {**info.get("env_kwargs", {}), **env_kwargs}
        env_fn = make_env_fn(args.env, env_kwargs)
        spec = get_algo(args.algo)
        agent = runs.load_model_file(args.model, args.algo, device=args.device)
        model_file = Path(args.model)
        output_dir = Path(args.output_dir or model_output_dir(args.folder, model_file))
    elif args.algo == SCRIPTED:
        env_fn = make_env_fn(runs.settle_env(args, None, "the planner"), env_kwargs)
        agent, spec = registry.scripted_planner(env_fn), None
        output_dir = Path(args.output_dir or Path(args.folder) / SCRIPTED / f"{env_name(args.env)}_eval")
    else:
        spec = get_algo(args.algo)
        trained = runs.load_trained_run(args, args.device)
        run_dir, agent, model_name = trained.run_dir, trained.model, trained.model_name
        selected = snapshots.selection_record(trained.selected)
        # The task the run trained on, unless told otherwise.
        env_kwargs = {**(trained.config.get("env_kwargs") or {}), **env_kwargs}
        env_fn = make_env_fn(args.env, env_kwargs)
        output_dir = Path(args.output_dir or run_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    # A render run (a few episodes, usually) writes its own result files in a folder it was not given.
    suffix = RENDER_SUFFIX if args.render and args.output_dir is None else ""
    metrics_path, episodes_path = output_dir / f"eval_metrics{suffix}.json", output_dir / f"eval_episodes{suffix}.csv"
    #: Every file written, and whether it existed before: reported after the episodes (not under the progress bar).
    written: list[tuple[Path, str]] = []

    def render(index: int, record: dict[str, Any], history: Any) -> None:
        if index >= args.render or history is None:
            return
        from urban_uav.render import save_trajectory_gif, save_trajectory_png

        stem = output_dir / f"episode_{index:03d}_seed_{record['seed']}"
        for ext, save in ((".png", save_trajectory_png), *([(".gif", save_trajectory_gif)] if args.gif else [])):
            path = stem.with_suffix(ext)
            written.append((path, commandline.written_how(path)))
            save(history, path)

    if model_file is not None:
        model_name = str(model_file)
    if block.name == "test":
        # Logged before the episodes are played: a test evaluation cut short was still looked at.
        model_path = model_file or (run_dir / str(model_name) if run_dir is not None else SCRIPTED)
        log = log_test_use(run_dir or output_dir, args, str(model_path), output_dir, episode_seeds)
        print(f"appended to {log}")
    progress = args.progress or sys.stdout.isatty()
    records = episodes.play_episodes(
        agent, env_fn, episode_seeds, spec=spec, on_episode_end=render, progress=progress, description=args.algo
    )
    agg = aggregate(records)
    paired = None
    if args.paired_with:
        reference = episodes.play_episodes(
            PAIRED_REFERENCES[args.paired_with](env_fn),
            env_fn,
            episode_seeds,
            progress=progress,
            description=args.paired_with,
        )
        paired = {
            "reference": args.paired_with,
            "reference_aggregate": aggregate(reference),
            **episodes.paired_differences(records, reference),
        }
    result = {
        "aggregate": agg,
        "episodes": records,
        "algo": args.algo,
        "env": args.env,
        "n_episodes": len(records),
        "env_kwargs": env_kwargs,
        "run_dir": None if run_dir is None else str(run_dir),
        "model": model_name,
        "selected": selected,
        "split": block.name,
        "seeds": [r["seed"] for r in records],
        "paired": paired,
    }
    for path in (metrics_path, episodes_path):
        written.append((path, commandline.written_how(path)))
    metrics_path.write_text(json.dumps(json_safe(result), indent=2) + "\n")
    with open(episodes_path, "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=["split", *records[0]])
        writer.writeheader()
        writer.writerows({"split": block.name, **record} for record in records)
    source = str(model_file or run_dir or "scripted planner")
    used = f"{block.name} seeds {episode_seeds[0]}-{episode_seeds[-1]}"
    print(f"{args.algo} on {args.env} ({source}), {used}: {format_metrics(agg)}")
    if paired is not None:
        print(episodes.format_paired(paired, f"the {args.paired_with}"))
    for path, how in written:
        print(f"{how} {path}")
    return {**result, "output_dir": output_dir, "written": [path for path, _ in written]}


def log_test_use(
    log_dir: Path, args: argparse.Namespace, model: str, output_dir: Path, episode_seeds: list[int]
) -> Path:
    """
    Append one JSON line to ``log_dir/test_split_uses.jsonl`` for an evaluation on the test seeds: when, what,
    on which commit and with which command.

    :param log_dir: the run folder (the output dir when there is none: a model file, the planner)
    :param args: the parsed command line
    :param model: the model file evaluated (or the planner)
    :param output_dir: where the results are written
    :param episode_seeds: the seeds played
    :return: the log file
    """
    record = {
        "time": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "split": "test",
        "algo": args.algo,
        "env": args.env,
        "model": model,
        "n_episodes": len(episode_seeds),
        "seeds": [episode_seeds[0], episode_seeds[-1]],
        "output_dir": str(output_dir),
        **runs.git_commit(),
        "command": commandline.command_line(),
        # The flags themselves: evaluate.main(argv) called from Python has another process's command line.
        "args": runs.plain_data(vars(args)),
    }
    path = Path(log_dir) / TEST_USES_FILE
    with open(path, "a") as file:
        file.write(json.dumps(record) + "\n")
    return path


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", type=str, default="pemaddpg", help=f"one of {sorted(registry.ALGOS)} or scripted")
    runs.add_run_arguments(parser, default_env=registry.DEFAULT_ENV)
    parser.add_argument(
        "--model",
        type=str,
        default=None,
        help="a model file itself: a policy file of zoo/export_policy.py or an older policy-only zip (their algo, "
        "env and env settings are recorded in them), or a full SB3 zip; default output dir: "
        f"<folder>/{EVALUATIONS_DIR}/<its name without .zip>",
    )
    parser.add_argument(
        "--onnx",
        type=str,
        default=None,
        help="a joint .onnx file of zoo/export.py, flown on ONNX Runtime without a torch model (its "
        f"algo, env and env settings are recorded in it); default output dir: <folder>/{EVALUATIONS_DIR}/onnx_<its "
        "name without .onnx>",
    )
    parser.add_argument(
        "--paired-with",
        type=str,
        default="",
        choices=["", *PAIRED_REFERENCES],
        help="also fly this reference on the same seeds and compare FT, FD, EP where both succeed",
    )
    parser.add_argument(
        "--split",
        type=str,
        default=seeds.DEFAULT_EVALUATION_SPLIT,
        choices=seeds.EVALUATION_SPLITS,
        help="the seed block played (seeds.py): dev (default, the 100 seeds of every result so far), validation "
        f"(learning curves, model selection) or test (the final test; each use logged in {TEST_USES_FILE})",
    )
    parser.add_argument("-n", "--n-episodes", type=int, default=100, help="episodes (the first N seeds of --split)")
    parser.add_argument("--env-kwargs", type=str, nargs="+", action=StoreDict, help="env settings over the run's")
    parser.add_argument(
        "--output-dir",
        type=str,
        default=None,
        help="where every file goes; default: the run folder (scripted: <folder>/scripted/<env>_eval; --model, "
        f"--onnx: under <folder>/{EVALUATIONS_DIR}/)",
    )
    parser.add_argument(
        "--render",
        type=int,
        default=0,
        help="write PNG trajectories of the first K episodes; without --output-dir the results are "
        f"eval_metrics{RENDER_SUFFIX}.json and eval_episodes{RENDER_SUFFIX}.csv (a run's eval_metrics.json stays)",
    )
    parser.add_argument("--gif", action="store_true", help="with --render: also a GIF of each")
    parser.add_argument(
        "-P",
        "--progress",
        action="store_true",
        help="show a progress bar over the episodes (tqdm, on stderr; shown anyway when stdout is a terminal)",
    )
    commandline.add_num_threads_argument(parser)
    parser.add_argument("--device", type=str, default="auto", help="torch device")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    return evaluate(parse_args(argv))
