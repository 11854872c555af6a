"""Train any zoo algorithm on a PettingZoo parallel env, rl-baselines3-zoo style.

rl_zoo3's ``ExperimentManager`` builds single-agent envs; this adds the stacked and agents-as-envs envs,
resumable checkpoints with the replay buffer, warm starts and the metrics files.

Quick start (a few minutes on 2 cores)::

    python zoo/train.py --algo pemaddpg --env urban_inspection_v2 -n 4000 -params learning_starts:1000

Hyperparameters come from ``hyperparams/<algo>.yml`` (the env id's entry, else ``default``), then
``-params key:value`` overrides; ``--env-kwargs`` is merged key by key over the YAML's ``env_kwargs``.
``-n`` counts environment steps for every algorithm (the agents-as-envs algorithms ``ddpg`` and ``mappo``
make ``n_agents`` SB3 timesteps of each). The run folder layout is described in ``pemaddpg_zoo/runs.py``.

From Python: :func:`resolve_hyperparams` -> :func:`create_model` builds a model from resolved
hyperparameters, :func:`train` runs a whole training from parsed arguments (see :func:`parse_args`).

Ctrl-C (SIGINT, to the process or its whole group) saves the model and exits with status 130; the
``SubprocVecEnv`` workers ignore it and are shut down by this process. ``-i`` reads the run's
``config.yml`` with a safe YAML loader, and its ``dict(...)`` strings (as those of the hyperparameter files
and of ``-params``) are read as literals, never run as code; the model ``.zip`` and ``replay_buffer.pkl``
themselves are pickles, so resume only from run folders you trust.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, ProgressBarCallback
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

from pemaddpg_zoo import commandline, episodes, optimize, registry, runs, snapshots, warm_start
from pemaddpg_zoo.callbacks import CsvWriter, EpisodeLogCallback, MetricsEvalCallback, SnapshotCallback
from pemaddpg_zoo.commandline import EXIT_INTERRUPTED, stop_on_sigterm
from pemaddpg_zoo.hyperparams import StoreDict, create_model, resolve_hyperparams
from pemaddpg_zoo.runs import MAX_TRAIN_SEED, VALIDATION_SEED
from sb3_pemaddpg.common.checkpoints import resume_seed


# -------------------------------------------------------------------------------------------- training
@dataclass
class TrainResult:
    """
    :param run_dir: the run folder
    :param model: the trained model (its envs closed)
    :param completed: training ran to its end (``training_complete.json`` written), else interrupted
    :param metrics: the last evaluation's aggregate (``None`` when interrupted)
    """

    run_dir: Path
    model: BaseAlgorithm
    completed: bool
    metrics: dict[str, float] | None

    @property
    def exit_status(self) -> int:
        """The command's exit status: 0, or :data:`EXIT_INTERRUPTED` after Ctrl-C."""
        return 0 if self.completed else EXIT_INTERRUPTED


def train(args: argparse.Namespace) -> TrainResult:
    """
    Run one training and write its run folder; with ``args.resume``, continue an unfinished run in its own
    folder from its latest checkpoint.

    :param args: the parsed command line (:func:`parse_args`)
    :return: the run folder, model, whether it completed, and the last evaluation's metrics
    """
    resume_dir, checkpoint, previous_config = None, None, None
    if args.resume:
        if args.trained_agent or args.hyperparams or args.env_kwargs or args.trial_id is not None:
            raise ValueError(
                "--resume continues a run with its own settings: drop -i, -params, --env-kwargs, --trial-id."
            )
        resume_dir, checkpoint = runs.resume_target(args.resume, args.log_folder, args.algo, args.env)
        previous_config = runs.read_config(resume_dir / "config.yml")
        # The run's own algorithm, task, seed, budget and evaluations.
        args.algo, args.env, args.seed = previous_config["algo"], previous_config["env"], previous_config["seed"]
        args.n_envs = previous_config["hyperparams"].get("n_envs")
        for key, value in previous_config.get("eval", {}).items():
            if key in ("eval_freq", "eval_episodes", "n_eval_envs"):
                setattr(args, key, value)
        if args.checkpoint_freq is None:
            args.checkpoint_freq = previous_config.get("checkpoint_freq")
        if args.save_freq < 0:
            args.save_freq = previous_config.get("save_freq", -1)
        args.keep_checkpoints = args.keep_checkpoints or previous_config.get("keep_checkpoints", False)
    spec: registry.AlgoSpec = registry.get_algo(args.algo)
    registry.get_env_factory(args.env)  # an unknown env id fails before anything is written
    warm_start.check_warm_start(args, spec)
    checkpoint_freq = runs.checkpoint_freq(args.checkpoint_freq, spec.cls)
    commandline.set_num_threads(args.num_threads)

    base, previous_dir, trained_agent_config = None, None, None
    if previous_config is not None:
        base = previous_config.get("hyperparams")
    elif args.trained_agent:
        if not (args.trained_agent.endswith(".zip") and os.path.isfile(args.trained_agent)):
            raise FileNotFoundError(f"--trained-agent {args.trained_agent!r} must be an existing .zip model file.")
        previous_dir = Path(args.trained_agent).parent
        if (previous_dir / "config.yml").is_file():
            # The trained agent's own settings (env kwargs included), so that it resumes on the same task.
            trained_agent_config = runs.read_config(previous_dir / "config.yml")
            base = trained_agent_config.get("hyperparams")
    hyperparams, source = resolve_hyperparams(
        args.algo, args.env, args.conf_file, args.hyperparams, args.env_kwargs, base=base
    )
    if args.trial_id is not None:
        hyperparams = optimize.load_trial_hyperparams(args, hyperparams)
        source += f" with trial {args.trial_id} of study {args.study_name!r}"
    if args.n_envs is not None:
        hyperparams["n_envs"] = args.n_envs
    n_envs = int(hyperparams.get("n_envs", 1))
    if previous_config is not None:
        n_timesteps = int(previous_config["n_timesteps"])
    else:
        n_timesteps = args.n_timesteps if args.n_timesteps > 0 else int(hyperparams.get("n_timesteps", 0))
    if n_timesteps <= 0:
        raise ValueError(f"No n_timesteps in {source}; pass -n.")
    seed = runs.training_seed(args.seed, n_envs)
    n_eval_envs = args.n_eval_envs or args.eval_episodes
    if args.eval_freq > 0:
        runs.validation_seeds(args.eval_episodes)  # a count the validation seeds cannot hold fails now
    env_kwargs = hyperparams["env_kwargs"]
    recorded = runs.recorded_hyperparams(hyperparams)
    env_fn = registry.make_env_fn(args.env, env_kwargs)
    registry.check_env(spec, env_fn)  # an unknown env kwarg or an unsupported space: no empty run folder
    # Built now, so that a task without this demonstrator fails before the run folder is made.
    demonstrator = registry.DEMONSTRATORS[args.warm_start](env_fn) if args.warm_start else None
    if args.verbose > 0:
        print(f"Hyperparameters from {source}:\n{yaml.safe_dump(runs.plain_data(recorded), sort_keys=True)}")

    if resume_dir is not None:
        from sb3_pemaddpg.common.checkpoints import checkpoint_steps

        run_dir = resume_dir
        runs.move_monitor_files(run_dir, checkpoint_steps(checkpoint))
    else:
        run_dir = runs.new_run_dir(args.log_folder, args.algo, args.env)
    vec_env_cls = {"dummy": DummyVecEnv, "subproc": SubprocVecEnv}[args.vec_env]
    env = registry.make_vec_env_for(spec, env_fn, n_envs, seed=seed, vec_env_cls=vec_env_cls, monitor_dir=str(run_dir))
    per_step = registry.agents_per_step(spec, env)
    if args.tensorboard_log is None:
        tensorboard_log = None
    else:
        tensorboard_log = (
            str(run_dir)
            if args.tensorboard_log == ""
            else os.path.join(args.tensorboard_log, registry.env_name(args.env))
        )

    first_episode, wall_offset, budget, warm_start_record = 0, 0.0, n_timesteps * per_step, None
    load_kwargs = dict(seed=seed, device=args.device, tensorboard_log=tensorboard_log, verbose=args.verbose)
    if checkpoint is not None:
        from sb3_pemaddpg.common.checkpoints import load_checkpoint

        if args.verbose > 0:
            print(f"Resuming {run_dir} from {checkpoint}")
        model, budget = load_checkpoint(spec.cls, checkpoint, env, **load_kwargs)
        snapshots.set_aside_abandoned_branch(run_dir, runs.CHECKPOINT_DIR, model.num_timesteps // per_step)
        warm_start.reattach_demonstrator(model, previous_config, env_fn)
        first_episode, wall_offset = runs.copy_previous_episodes(run_dir, run_dir, model.num_timesteps // per_step)
        runs.keep_rows_up_to(
            run_dir / "eval_metrics.csv",
            run_dir / "eval_metrics.csv",
            model.num_timesteps // per_step,
            episodes.EVAL_METRICS_COLUMNS,
        )
    elif args.trained_agent:
        if args.verbose > 0:
            print(f"Loading the trained agent {args.trained_agent}")
        model = spec.cls.load(args.trained_agent, env=env, **load_kwargs)
        # The run's seed would replay the first segment's episodes and noise from step 0: a fresh one.
        model.set_random_seed(resume_seed(seed, model.num_timesteps))
        warm_start.reattach_demonstrator(model, trained_agent_config, env_fn)
        buffer_path = previous_dir / "replay_buffer.pkl"
        if buffer_path.is_file() and hasattr(model, "load_replay_buffer"):
            if args.verbose > 0:
                print(f"Loading the replay buffer {buffer_path}")
            model.load_replay_buffer(buffer_path)
        warm_start.restore_demonstrations(model, previous_dir, args.verbose)
        first_episode, wall_offset = runs.copy_previous_episodes(previous_dir, run_dir, model.num_timesteps // per_step)
    else:
        model = create_model(args.algo, env, hyperparams, seed, args.device, tensorboard_log, args.verbose)
        if demonstrator is not None:
            warm_start_record = warm_start.warm_start(model, demonstrator, args, spec, env_fn, n_envs, seed)

    if previous_config is not None:
        config = previous_config
        config["save_freq"] = args.save_freq  # a snapshot frequency given to the resume holds for the next one
        config["keep_checkpoints"] = args.keep_checkpoints
        config.setdefault("resumes", []).append(
            {
                "checkpoint": checkpoint.name,
                "num_timesteps": model.num_timesteps // per_step,
                **runs.git_commit(),
                "command": commandline.command_line(),
            }
        )
    else:
        config = {
            "algo": args.algo,
            "env": args.env,
            "exp_id": int(run_dir.name.rsplit("_", 1)[1]),
            "seed": seed,
            "n_timesteps": n_timesteps,
            "hyperparams": recorded,
            "hyperparams_source": source,
            "env_kwargs": env_kwargs,
            "fixed_kwargs": spec.fixed_kwargs,
            "env_kind": spec.env_kind,
            "eval": {
                "eval_freq": args.eval_freq,
                "eval_episodes": args.eval_episodes,
                "n_eval_envs": n_eval_envs,
                "validation_seed": VALIDATION_SEED,
            },
            "warm_start": warm_start_record,
            "checkpoint_freq": checkpoint_freq,
            "save_freq": args.save_freq,
            "keep_checkpoints": args.keep_checkpoints,
            "trained_agent": args.trained_agent or None,
            "initial_num_timesteps": model.num_timesteps // per_step,
            "versions": runs.package_versions(),
            **runs.git_commit(),
            "command": commandline.command_line(),
        }
    (run_dir / "config.yml").write_text(yaml.safe_dump(runs.plain_data(config), sort_keys=False))
    if args.verbose > 0:
        print(f"Log path: {run_dir}")

    callbacks: list[BaseCallback] = [EpisodeLogCallback(run_dir / "episodes.csv", per_step, first_episode, wall_offset)]
    eval_callback = None
    if args.eval_freq > 0:
        eval_env = registry.make_vec_env_for(spec, env_fn, n_eval_envs, seed=VALIDATION_SEED)
        eval_callback = MetricsEvalCallback(
            eval_env,
            seed=VALIDATION_SEED,
            agents_per_step=per_step,
            n_eval_episodes=args.eval_episodes,
            eval_freq=max(args.eval_freq // n_envs, 1),
            best_model_save_path=str(run_dir),
            log_path=str(run_dir),
            deterministic=True,
            verbose=args.verbose,
        )
        if checkpoint is not None:
            eval_callback.restore(model.num_timesteps // per_step)
        callbacks.append(eval_callback)
    checkpoint_callback = None
    if checkpoint_freq > 0:
        from sb3_pemaddpg.common.checkpoints import ResumableCheckpointCallback

        # In env steps, as it names its checkpoints: it divides SB3's agent steps of agents-as-envs itself.
        checkpoint_callback = ResumableCheckpointCallback(
            checkpoint_freq, run_dir / runs.CHECKPOINT_DIR, verbose=args.verbose
        )
        callbacks.append(checkpoint_callback)
    if args.save_freq > 0:
        callbacks.append(
            SnapshotCallback(
                max(args.save_freq // n_envs, 1),
                str(run_dir),
                agents_per_step=per_step,
                name_prefix="rl_model",
                save_replay_buffer=args.save_replay_buffer,
                verbose=1,
            )
        )
    if checkpoint is not None:
        # SB3's evaluations and snapshots fire when their call count is a multiple of their frequency: count the
        # calls before the stop too, so that a resumed run evaluates and snapshots where the uninterrupted run would.
        for callback in callbacks:
            callback.n_calls = model.num_timesteps // model.n_envs
    if args.progress:
        callbacks.append(ProgressBarCallback())

    learn_kwargs: dict[str, Any] = {}
    if args.log_interval > -1:
        learn_kwargs["log_interval"] = args.log_interval
    start_timesteps = model.num_timesteps
    completed = False
    allow_sigint = None
    start = time.perf_counter()
    try:
        # A resumed run's budget is what its checkpoint has left; SB3 adds the steps done to it, so the
        # schedules go on from where they were.
        model.learn(
            budget,
            callback=callbacks,
            reset_num_timesteps=checkpoint is None and not args.trained_agent,
            tb_log_name=args.algo,
            **learn_kwargs,
        )
        completed = True
    except KeyboardInterrupt:
        allow_sigint = commandline.defer_interrupts()
        print(
            "Interrupted: saving the model (further Ctrl-C ignored until saved); training_complete.json is "
            "not written.",
            flush=True,
        )
    finally:
        wall_time = time.perf_counter() - start
        for callback in callbacks:
            if not isinstance(callback, CheckpointCallback):
                callback.on_training_end()  # flush and close the CSV files, also after Ctrl-C
        registry.close_vec_env(env)
        registry.close_vec_env(eval_callback.eval_env if eval_callback else None)

    runs.save_model_files(model, run_dir, args.env, args.save_replay_buffer, args.verbose)
    if not completed:
        if checkpoint_callback is not None and model.num_timesteps > start_timesteps:
            from sb3_pemaddpg.common.checkpoints import save_checkpoint

            # The stop is a checkpoint too: --resume loses none of the steps stored. It came in the middle of
            # a step, so the resume starts a fresh episode (with a fresh seed) instead of this one's state.
            path = save_checkpoint(model, run_dir / runs.CHECKPOINT_DIR, random_state=False)
            print(f"Checkpoint {path}: continue with python zoo/train.py --resume {run_dir}", flush=True)
        if allow_sigint is not None:
            allow_sigint()
        return TrainResult(run_dir, model, False, None)

    metrics = eval_callback.last_aggregate if eval_callback is not None else None
    if metrics is None:
        # No evaluation during training: a final one on the validation seeds, written like the others.
        records = episodes.play_episodes(model, env_fn, runs.validation_seeds(args.eval_episodes), spec=spec)
        metrics = {"timesteps": model.num_timesteps // per_step, **episodes.aggregate(records)}
        writer = CsvWriter(run_dir / "eval_metrics.csv", episodes.EVAL_METRICS_COLUMNS)
        writer.write(metrics)
        writer.close()
    steps = (model.num_timesteps - start_timesteps) // per_step
    summary = {
        "num_timesteps": model.num_timesteps // per_step,
        # A resumed run's wall time includes the time to its checkpoint (a run trained on with -i: its own).
        "wall_time_s": round(wall_time + (wall_offset if checkpoint is not None else 0.0), 3),
        "steps_per_second": round(steps / max(wall_time, 1e-9), 3),
        "algo": args.algo,
        "env": args.env,
        "seed": seed,
    }
    (run_dir / "training_complete.json").write_text(json.dumps(summary, indent=2) + "\n")
    if not args.keep_checkpoints:  # the budget is done: nothing left to resume, and each holds a replay buffer
        snapshots.remove_finished_checkpoints(run_dir / runs.CHECKPOINT_DIR, args.verbose)
    print(f"Trained {steps} env steps in {wall_time:.1f} s ({summary['steps_per_second']:.1f} steps/s).")
    print(f"Evaluation at {int(metrics['timesteps'])} steps: {episodes.format_metrics(metrics)}")
    return TrainResult(run_dir, model, True, metrics)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line, rl-zoo's flag names and meanings."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algo", type=str, default="pemaddpg", help=f"one of {sorted(registry.ALGOS)}")
    parser.add_argument(
        "--env",
        type=str,
        default=registry.DEFAULT_ENV,
        help=f"one of {sorted(registry.ENVS)} or module:factory of a PettingZoo parallel env "
        f"(default {registry.DEFAULT_ENV})",
    )
    parser.add_argument(
        "-tb",
        "--tensorboard-log",
        nargs="?",
        const="",
        default=None,
        help="TensorBoard events: in the run folder (no value) or under FOLDER/<env>/",
    )
    parser.add_argument(
        "-i",
        "--trained-agent",
        type=str,
        default="",
        help="resume from this model .zip (step counter continues; its replay buffer is loaded). "
        "The model and buffer are pickles: load only files you trust",
    )
    parser.add_argument(
        "-n",
        "--n-timesteps",
        type=int,
        default=-1,
        help="environment steps (further steps with -i); default: the YAML's n_timesteps",
    )
    commandline.add_num_threads_argument(parser)
    parser.add_argument("--log-interval", type=int, default=-1, help="log every N episodes/rollouts (-1: default)")
    parser.add_argument(
        "--eval-freq",
        type=int,
        default=commandline.DEFAULT_EVAL_FREQ,
        help="evaluate every N environment steps (<= 0: only a final evaluation); eval_metrics.csv "
        "is the learning curve (MCR against environment steps)",
    )
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=20,
        help="episodes per evaluation, one per validation seed (500000, 500001, ...: disjoint from "
        "the training and the final evaluation seeds)",
    )
    parser.add_argument(
        "--n-eval-envs",
        type=int,
        default=None,
        help="env copies of the evaluations (default: one per episode, so episode i is validation "
        "seed i; fewer copies play several episodes of one seed's stream)",
    )
    parser.add_argument(
        "--save-freq",
        type=int,
        default=-1,
        help="SB3 model snapshot (rl_model_<steps>_steps.zip) every N environment steps (--resume: "
        "the run's own, unless given)",
    )
    parser.add_argument(
        "--checkpoint-freq",
        type=int,
        default=None,
        help=f"resumable checkpoint (model, replay and demonstration buffers, budget; the last two "
        f"kept, in {runs.CHECKPOINT_DIR}/) every N environment steps; 0: off (default "
        f"{runs.DEFAULT_CHECKPOINT_FREQ:,} for off-policy algorithms, off for MAPPO)",
    )
    parser.add_argument(
        "--keep-checkpoints",
        action="store_true",
        help=f"keep the resumable checkpoints ({runs.CHECKPOINT_DIR}/) of a run that finished its budget; by "
        "default they are removed at its end (each holds a replay buffer). A stopped or crashed run always keeps "
        "them for --resume, which keeps this setting of the run; branches abandoned by a resume from an older "
        "checkpoint (checkpoints/abandoned_at_<steps>/) are never removed",
    )
    parser.add_argument(
        "--resume",
        type=str,
        default="",
        help="continue an unfinished run in its own folder from its latest checkpoint: the run "
        "folder, one of its checkpoint folders, or its exp id under -f/--algo/--env (its own "
        "settings and budget; from a periodic checkpoint on a DummyVecEnv, bit for bit the uninterrupted "
        "run; otherwise with a seed derived from the run's seed and step count)",
    )
    warm_start.add_warm_start_arguments(parser)
    parser.add_argument("--save-replay-buffer", action="store_true", help="save the replay buffer too")
    parser.add_argument("-f", "--log-folder", type=str, default="logs", help="the log folder")
    parser.add_argument("--seed", type=int, default=-1, help=f"random seed (-1: random; below {MAX_TRAIN_SEED})")
    parser.add_argument("--vec-env", type=str, default="dummy", choices=["dummy", "subproc"], help="VecEnv type")
    parser.add_argument("--n-envs", type=int, default=None, help="env copies (default: the YAML's n_envs, else 1)")
    parser.add_argument("--device", type=str, default="auto", help="torch device: auto, cpu, cuda")
    parser.add_argument(
        "-params",
        "--hyperparams",
        type=str,
        nargs="+",
        action=StoreDict,
        help="override hyperparameters, e.g. learning_rate:0.001 policy_kwargs:'dict(net_arch=[64])'",
    )
    parser.add_argument(
        "--env-kwargs",
        type=str,
        nargs="+",
        action=StoreDict,
        help="env keyword arguments, e.g. max_steps:100 n_followers:4",
    )
    parser.add_argument(
        "-conf", "--conf-file", type=str, default=None, help="hyperparameter YAML (default: hyperparams/<algo>.yml)"
    )
    parser.add_argument("-P", "--progress", action="store_true", help="show a progress bar (tqdm, rich)")
    parser.add_argument("--verbose", type=int, default=1, help="0: quiet, 1: info, 2: debug")
    optimize.add_optuna_arguments(parser)
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> TrainResult | Any:
    """One training, or with ``-optimize`` a hyperparameter search (then the ``optuna.Study``)."""
    args = parse_args(argv)
    if args.optimize_hyperparameters:
        return optimize.hyperparameters_optimization(args)
    return train(args)


def cli() -> int:
    """``python zoo/train.py``: the exit status of the training (130 when interrupted)."""
    stop_on_sigterm()
    try:
        result = main()
    except KeyboardInterrupt:  # before or after training (building the envs, a search): nothing to save
        print("Interrupted.", file=sys.stderr)
        return EXIT_INTERRUPTED
    return result.exit_status if isinstance(result, TrainResult) else 0
