"""``zoo/train.py``: train any zoo algorithm on a PettingZoo parallel env, with rl_zoo3's flags.

The command line of :class:`~pemaddpg_zoo.experiment.ZooExperimentManager` (rl_zoo3's ``ExperimentManager``
for multi-agent runs): rl_zoo3's flags, and the zoo's own (``--resume``, ``--checkpoint-freq``,
``--keep-checkpoints``, ``--warm-start`` and its settings, ``--num-threads``, ``--n-envs``).

Quick start (a few minutes on 2 cores)::

    python zoo/train.py --algo pemaddpg --env urban_inspection_v2 -n 4000 -params learning_starts:1000

Hyperparameters come from ``hyperparams/<algo>.yml`` (the env id's entry, else ``default``), then
``-params key:value`` overrides; ``--env-kwargs`` is merged key by key over the YAML's ``env_kwargs``.
``-n`` counts environment steps for every algorithm (the agents-as-envs algorithms ``ddpg`` and ``mappo``
make ``n_agents`` SB3 timesteps of each). The run folder layout is described in ``pemaddpg_zoo/runs.py``.

From Python: ``ZooExperimentManager(algo, env_id, ...).train()``; :func:`train` runs one from parsed
arguments (see :func:`parse_args`).

Ctrl-C (SIGINT, to the process or its whole group) saves the model and exits with status 130; the
``SubprocVecEnv`` workers ignore it and are shut down by this process. ``-i`` reads the run's
``config.yml`` with a safe YAML loader, and its ``dict(...)`` strings (as those of the hyperparameter files
and of ``-params``) are read as literals, never run as code; the model ``.zip`` and ``replay_buffer.pkl``
themselves are pickles, so resume only from run folders you trust.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from pemaddpg_zoo import commandline, optimize, registry, runs, warm_start
from pemaddpg_zoo.commandline import EXIT_INTERRUPTED, stop_on_sigterm
from pemaddpg_zoo.experiment import TrainResult, TrialReference, ZooExperimentManager
from pemaddpg_zoo.hyperparams import StoreDict
from pemaddpg_zoo.runs import MAX_TRAIN_SEED


# -------------------------------------------------------------------------------------------- training
def experiment_manager(args: argparse.Namespace) -> ZooExperimentManager:
    """
    The :class:`~pemaddpg_zoo.experiment.ZooExperimentManager` of a parsed command line.

    :param args: the parsed command line (:func:`parse_args`)
    """
    trial = None
    if args.trial_id is not None:
        trial = TrialReference(args.trial_id, args.study_name, args.storage)
    return ZooExperimentManager(
        args.algo,
        args.env,
        args.log_folder,
        n_timesteps=args.n_timesteps,
        hyperparams=args.hyperparams,
        env_kwargs=args.env_kwargs,
        config=args.conf_file,
        seed=args.seed,
        n_envs=args.n_envs,
        eval_freq=args.eval_freq,
        n_eval_episodes=args.eval_episodes,
        n_eval_envs=args.n_eval_envs,
        save_freq=args.save_freq,
        checkpoint_freq=args.checkpoint_freq,
        keep_checkpoints=args.keep_checkpoints,
        trained_agent=args.trained_agent,
        resume=args.resume,
        warm_start_settings=warm_start.WarmStartSettings.from_args(args),
        trial=trial,
        search=optimize.SearchSettings.from_args(args),
        tensorboard_log=args.tensorboard_log,
        log_interval=args.log_interval,
        save_replay_buffer=args.save_replay_buffer,
        vec_env_type=args.vec_env,
        device=args.device,
        show_progress=args.progress,
        verbose=args.verbose,
        num_threads=args.num_threads,
        command_args=vars(args),
    )


def train(args: argparse.Namespace) -> TrainResult:
    """
    Run one training and write its run folder; with ``args.resume``, continue an unfinished run in its own
    folder from its latest checkpoint.

    :param args: the parsed command line (:func:`parse_args`)
    :return: the run folder, model, whether it completed, and the last evaluation's metrics
    """
    return experiment_manager(args).train()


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
    parser.add_argument(
        "-P",
        "--progress",
        action="store_true",
        help="show a progress bar (tqdm, rich) of the run's environment steps over its whole budget (-n); a "
        "resumed run's starts at its checkpoint's step",
    )
    parser.add_argument("--verbose", type=int, default=1, help="0: quiet, 1: info, 2: debug")
    optimize.add_optuna_arguments(parser)
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> TrainResult | Any:
    """One training, or with ``-optimize`` a hyperparameter search (then the ``optuna.Study``)."""
    args = parse_args(argv)
    if args.optimize_hyperparameters:
        return experiment_manager(args).hyperparameters_optimization()
    return train(args)


def cli() -> int:
    """``python zoo/train.py``: the exit status of the training (130 when interrupted; 2, with one line, for
    settings refused before anything trains: an unknown ``--env``, ``--algo`` or hyperparameter)."""
    stop_on_sigterm()
    args = parse_args()
    try:
        manager = experiment_manager(args)
    except (ValueError, FileNotFoundError) as error:
        print(f"train.py: error: {error}", file=sys.stderr)
        return 2
    try:
        result = manager.hyperparameters_optimization() if args.optimize_hyperparameters else manager.train()
    except KeyboardInterrupt:  # before or after training (building the envs, a search): nothing to save
        print("Interrupted.", file=sys.stderr)
        return EXIT_INTERRUPTED
    return result.exit_status if isinstance(result, TrainResult) else 0
