"""``train.py -optimize``: rl-baselines3-zoo's search flags (same names and meanings), the zoo's task (algo
and env as ``train.py`` resolves them) as a model builder, the search itself, and ``--trial-id``.

``sensitivity.py`` reuses the storage (:mod:`~pemaddpg_zoo.optuna_storage`), the objective
(:mod:`~pemaddpg_zoo.optuna_objective`) and the runner (:mod:`~pemaddpg_zoo.optuna_study`) with its own grid.
rl_zoo3's ``ExperimentManager.hyperparameters_optimization`` builds single-agent envs and noise; here the
model comes from the zoo's multi-agent envs (stacked or agents-as-envs) and ``create_model``.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from typing import Any

import optuna

from pemaddpg_zoo import hyperparams_opt, optuna_objective, optuna_study, registry, seeds
from pemaddpg_zoo.commandline import redact_credentials, set_num_threads
from pemaddpg_zoo.hyperparams import check_hyperparams, create_model, parse_kwargs, resolve_hyperparams
from pemaddpg_zoo.optuna_storage import add_storage_arguments, storage_url


# ------------------------------------------------------------------------------------------------- CLI
def add_optuna_arguments(parser: argparse.ArgumentParser) -> None:
    """The search flags of ``train.py`` (rl-baselines3-zoo's names and meanings, plus storage heartbeats)."""
    group = parser.add_argument_group("hyperparameter optimization (Optuna)")
    group.add_argument(
        "-optimize",
        "--optimize-hyperparameters",
        action="store_true",
        default=False,
        help="Run a hyperparameter search instead of one training",
    )
    group.add_argument("--n-trials", type=int, default=500, help="Trials this worker runs (rl-zoo: per worker)")
    group.add_argument(
        "--max-total-trials",
        type=int,
        default=None,
        help="Trials of the whole study, over all workers (complete, pruned and running ones count); "
        "replaces --n-trials",
    )
    group.add_argument("--n-jobs", type=int, default=1, help="Parallel trials (threads) in this process")
    group.add_argument("--sampler", type=str, default="tpe", choices=optuna_study.SAMPLERS, help="Optuna sampler")
    group.add_argument("--pruner", type=str, default="median", choices=optuna_study.PRUNERS, help="Optuna pruner")
    group.add_argument("--n-startup-trials", type=int, default=10, help="Trials before TPE and the pruner act")
    group.add_argument(
        "--n-evaluations",
        type=int,
        default=None,
        help="Evaluations per trial, the pruner's steps (default: one every 100 000 steps, at least 2)",
    )
    group.add_argument(
        "--optimization-metric",
        type=str,
        default="reward",
        choices=optuna_objective.METRICS,
        help=f"Value of a trial: mean evaluation reward, or mission completion rate (success rate; "
        f"needs --eval-episodes >= {optuna_objective.MIN_MCR_EPISODES} to prune on)",
    )
    group.add_argument(
        "--grid",
        type=str,
        nargs="+",
        default=None,
        metavar="KEY=V1,V2",
        help="Search space of --sampler grid, e.g. learning_rate=1e-4,3e-4 net_arch=small,big",
    )
    add_storage_arguments(group)
    group.add_argument(
        "--study-name",
        type=str,
        default=None,
        help="Study to create or continue (default <algo>_<env>); the same name on every worker",
    )
    group.add_argument(
        "--trial-id",
        type=int,
        default=None,
        help="Without -optimize: train with the hyperparameters of this trial of --study-name",
    )
    group.add_argument(
        "--optimization-log-path",
        type=str,
        default=None,
        help="Folder for each trial's evaluations and best model (trial_<n>/)",
    )
    group.add_argument("--no-optim-plots", action="store_true", default=False, help="Do not draw the study's plots")


# ------------------------------------------------------------------------------------------- zoo glue
@dataclass
class ZooTask:
    """
    The zoo's view of one algo on one env, resolved from ``train.py``'s flags.

    :param algo: the algo
    :param env_id: the env id
    :param base: its resolved hyperparameters, ``policy_kwargs`` as a dict, zoo keys (``n_timesteps``...) kept
    :param n_timesteps: environment steps per trial
    :param n_envs: training env copies
    :param device: the torch device
    """

    algo: str
    env_id: str
    base: dict[str, Any]
    n_timesteps: int
    n_envs: int = 1
    device: str = "auto"

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ZooTask:
        """Resolve ``--algo --env -n -params --env-kwargs -conf --n-envs --device`` as ``train.py`` does."""

        hyperparams, source = resolve_hyperparams(
            args.algo, args.env, args.conf_file, args.hyperparams, args.env_kwargs
        )
        if args.n_envs is not None:
            hyperparams["n_envs"] = args.n_envs
        n_timesteps = args.n_timesteps if args.n_timesteps > 0 else int(hyperparams.get("n_timesteps", 0))
        if n_timesteps <= 0:
            raise ValueError(f"No n_timesteps in {source}; pass -n.")
        if "policy_kwargs" in hyperparams:
            # Sampled network settings are merged into the YAML's, so they must be a dict here.
            hyperparams["policy_kwargs"] = parse_kwargs("policy_kwargs", hyperparams["policy_kwargs"])
        return cls(args.algo, args.env, hyperparams, n_timesteps, int(hyperparams.get("n_envs", 1)), args.device)

    def check(self, hyperparams: dict[str, Any], source: str) -> None:
        """Fail now, not in every trial, on keys the algo does not take (``check_hyperparams``)."""
        check_hyperparams(self.algo, {k: v for k, v in hyperparams.items() if k != "policy_kwargs"}, source)

    def builder(self) -> optuna_objective.ModelBuilder:
        """``(hyperparams, seed) -> TrialModel`` through ``create_model`` and the zoo's envs."""
        spec = registry.get_algo(self.algo)
        env_fn = registry.make_env_fn(self.env_id, self.base.get("env_kwargs") or {})

        def build(hyperparams: dict[str, Any], seed: int | None) -> optuna_objective.TrialModel:
            env = registry.make_vec_env_for(spec, env_fn, self.n_envs, seed=seed)
            # Trials are scored on the validation block, as the learning curves: never on the dev or test seeds.
            eval_env = registry.make_vec_env_for(spec, env_fn, 1, seed=seeds.VALIDATION_SEED)
            model = create_model(self.algo, env, hyperparams, seed, self.device, None, verbose=0)
            return optuna_objective.TrialModel(model, eval_env, registry.agents_per_step(spec, env))

        return build


def hyperparameters_optimization(args: argparse.Namespace) -> optuna.Study:
    """
    ``train.py -optimize``: create or continue the study, run this worker's trials, write the report under
    ``<log folder>/<algo>/optuna_<study>/``.

    :param args: ``train.py``'s parsed command line
    :return: the study
    """
    if getattr(args, "trained_agent", ""):
        raise ValueError("-optimize builds every trial's model from scratch; it does not go with -i/--trained-agent.")
    set_num_threads(getattr(args, "num_threads", 1))
    task = ZooTask.from_args(args)
    n_evaluations = args.n_evaluations if args.n_evaluations is not None else max(2, task.n_timesteps // 100_000)
    if n_evaluations < 1 or task.n_timesteps < n_evaluations:
        raise ValueError(f"--n-evaluations must lie in [1, n_timesteps={task.n_timesteps}], got {n_evaluations}.")
    if args.n_startup_trials < 0:
        raise ValueError(f"--n-startup-trials must be >= 0, got {args.n_startup_trials}.")
    if args.trial_id is not None:
        raise ValueError("--trial-id trains one trial's hyperparameters; it does not go with -optimize.")
    optuna_objective.check_metric(args.optimization_metric, args.pruner, args.eval_episodes)
    grid = optuna_study.parse_grid(args.grid)
    if grid and args.sampler != "grid":
        raise ValueError("--grid is the search space of --sampler grid; pass --sampler grid with it.")
    if grid:
        task.check(hyperparams_opt.apply_overrides({}, {k: v[0] for k, v in grid.items()}), "--grid")
    seed = args.seed if args.seed >= 0 else None
    study_name = args.study_name or f"{args.algo}_{registry.env_name(args.env)}"
    settings = {
        "algo": args.algo,
        "env": args.env,
        "n_timesteps": task.n_timesteps,
        "metric": args.optimization_metric,
        "n_eval_episodes": args.eval_episodes,
        "n_evaluations": n_evaluations,
        "sampler": args.sampler,
        "grid": grid,
    }
    study = optuna_study.open_study(
        args,
        study_name,
        settings,
        optuna_study.make_sampler(args.sampler, seed, args.n_startup_trials, grid),
        optuna_study.make_pruner(args.pruner, args.n_startup_trials, n_evaluations),
    )
    if args.verbose:
        url = storage_url(args.storage, args.log_folder)
        print(
            f"Study {study_name!r} in {redact_credentials(url)}: {len(study.trials)} trials so far; "
            f"sampler {args.sampler}, pruner {args.pruner}, {n_evaluations} evaluations of "
            f"{args.eval_episodes} episodes per trial.",
            flush=True,
        )
    objective = optuna_objective.Objective(
        optuna_objective.sampled_setup(args.algo, task.base, seed, grid),
        task.builder(),
        task.n_timesteps,
        n_evaluations,
        args.eval_episodes,
        args.optimization_metric,
        args.optimization_log_path,
        args.verbose,
    )
    interrupted = optuna_study.run_study(study, objective, args.n_trials, args.max_total_trials, args.n_jobs)
    folder = os.path.join(args.log_folder, args.algo, f"optuna_{study_name}")
    report = optuna_study.write_report(
        study, folder, f"Hyperparameter search: {args.algo} on {args.env}", plots=not args.no_optim_plots
    )
    if args.verbose:
        counts = ", ".join(f"{n} {s}" for s, n in sorted(optuna_study.state_counts(study).items()))
        print(f"Trials: {counts}. Report: {report}", flush=True)
    if interrupted:  # after the report of the finished trials: train.py exits with 130
        raise KeyboardInterrupt
    return study


def load_trial_hyperparams(
    algo: str,
    study_name: str | None,
    storage: str | None,
    log_folder: str,
    trial_id: int,
    base: dict[str, Any],
) -> dict[str, Any]:
    """
    ``--trial-id`` without ``-optimize``: ``base`` with the stored trial's params, converted by the same
    sampler (or grid) that made them.

    :param algo: the algorithm the training runs (the study's must be the same)
    :param study_name: the study's name
    :param storage: the study's storage URL (``None``: the SQLite file in ``log_folder``)
    :param log_folder: the log folder
    :param trial_id: the trial's number
    :param base: the resolved hyperparameters (``policy_kwargs`` a dict or the YAML's string)
    :return: the trial's hyperparameters
    """

    if "policy_kwargs" in base:
        base = {**base, "policy_kwargs": parse_kwargs("policy_kwargs", base["policy_kwargs"])}
    if study_name is None:
        raise ValueError("--trial-id needs --study-name (and --storage if the study is not in the log folder).")
    study = optuna.load_study(study_name=study_name, storage=storage_url(storage, log_folder))
    searched = study.user_attrs.get("settings", {}).get("algo")
    if searched is not None and searched != algo:
        raise ValueError(f"Study {study_name!r} searched algo {searched!r}, not --algo {algo!r}.")
    matches = [t for t in study.get_trials(deepcopy=False) if t.number == trial_id]
    if not matches:
        raise ValueError(f"Study {study_name!r} has no trial {trial_id} (it has {len(study.trials)}).")
    params = matches[0].params
    if study.user_attrs.get("settings", {}).get("sampler") == "grid":
        return hyperparams_opt.apply_overrides(base, params)
    return hyperparams_opt.merge_hyperparams(base, hyperparams_opt.hyperparams_of_params(algo, params))
