"""``train.py -optimize``: the search flags (rl-baselines3-zoo's names and meanings) and their settings
(:class:`SearchSettings`), the task a trial trains on (:class:`ZooTask`: its hyperparameters and a model
builder on the zoo's envs), and ``--trial-id``'s hyperparameters. The search itself is
:meth:`pemaddpg_zoo.experiment.ZooExperimentManager.hyperparameters_optimization`; ``zoo/paper/sensitivity.py``
reuses the task, the storage (:mod:`~pemaddpg_zoo.optuna_storage`), the objective
(:mod:`~pemaddpg_zoo.optuna_objective`) and the runner (:mod:`~pemaddpg_zoo.optuna_study`) with its own grid.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Any

import optuna

from pemaddpg_zoo import hyperparams_opt, optuna_objective, optuna_study, registry, seeds
from pemaddpg_zoo.hyperparams import budget_of, check_hyperparams, create_model, parse_kwargs, resolve_hyperparams
from pemaddpg_zoo.optuna_storage import StorageSettings, add_storage_arguments, storage_url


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
    def resolve(
        cls,
        algo: str,
        env_id: str,
        conf_file: str | None = None,
        overrides: dict[str, Any] | None = None,
        env_kwargs: dict[str, Any] | None = None,
        n_timesteps: int = -1,
        n_envs: int | None = None,
        device: str = "auto",
    ) -> ZooTask:
        """The task with its hyperparameters resolved as ``train.py`` resolves them (``resolve_hyperparams``).

        :param algo: the algorithm
        :param env_id: the env id
        :param conf_file: the hyperparameter YAML (default ``hyperparams/<algo>.yml``)
        :param overrides: ``-params`` values
        :param env_kwargs: ``--env-kwargs`` values
        :param n_timesteps: environment steps per trial (``<= 0``: the YAML's)
        :param n_envs: env copies (default: the YAML's)
        :param device: the torch device
        """
        hyperparams, source = resolve_hyperparams(algo, env_id, conf_file, overrides, env_kwargs)
        if n_envs is not None:
            hyperparams["n_envs"] = n_envs
        return cls.of_hyperparams(algo, env_id, hyperparams, budget_of(hyperparams, n_timesteps, source), device)

    @classmethod
    def of_hyperparams(
        cls, algo: str, env_id: str, hyperparams: dict[str, Any], n_timesteps: int, device: str = "auto"
    ) -> ZooTask:
        """The task of resolved hyperparameters (``policy_kwargs`` becomes a dict: samples merge into it)."""
        hyperparams = dict(hyperparams)
        if "policy_kwargs" in hyperparams:
            hyperparams["policy_kwargs"] = parse_kwargs("policy_kwargs", hyperparams["policy_kwargs"])
        return cls(algo, env_id, hyperparams, n_timesteps, int(hyperparams.get("n_envs", 1)), device)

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


@dataclass(frozen=True)
class SearchSettings:
    """
    A hyperparameter search (``train.py -optimize``; rl-baselines3-zoo's flags and meanings).

    :param n_trials: trials this worker runs
    :param max_total_trials: trials of the whole study over all workers (replaces ``n_trials``)
    :param n_jobs: parallel trials (threads) in this process
    :param sampler: one of :data:`~pemaddpg_zoo.optuna_study.SAMPLERS`
    :param pruner: one of :data:`~pemaddpg_zoo.optuna_study.PRUNERS`
    :param n_startup_trials: trials before TPE and the pruner act
    :param n_evaluations: evaluations per trial, the pruner's steps (``None``: one every 100 000 steps, >= 2)
    :param metric: a trial's value: ``"reward"`` or ``"mcr"``
    :param grid: the search space of ``sampler="grid"`` (``{key: [values]}``)
    :param study_name: the study (``None``: ``<algo>_<env>``)
    :param storage: the study's storage and heartbeats
    :param optimization_log_path: per-trial folders with evaluations and best model
    :param plots: draw the study's plots in its report
    """

    n_trials: int = 500
    max_total_trials: int | None = None
    n_jobs: int = 1
    sampler: str = "tpe"
    pruner: str = "median"
    n_startup_trials: int = 10
    n_evaluations: int | None = None
    metric: str = "reward"
    grid: dict[str, list[Any]] | None = None
    study_name: str | None = None
    storage: StorageSettings = StorageSettings()
    optimization_log_path: str | None = None
    plots: bool = True

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> SearchSettings:
        """The settings of :func:`add_optuna_arguments`' flags."""
        return cls(
            n_trials=args.n_trials,
            max_total_trials=args.max_total_trials,
            n_jobs=args.n_jobs,
            sampler=args.sampler,
            pruner=args.pruner,
            n_startup_trials=args.n_startup_trials,
            n_evaluations=args.n_evaluations,
            metric=args.optimization_metric,
            grid=optuna_study.parse_grid(args.grid),
            study_name=args.study_name,
            storage=StorageSettings.from_args(args),
            optimization_log_path=args.optimization_log_path,
            plots=not args.no_optim_plots,
        )

    def evaluations(self, n_timesteps: int) -> int:
        """Evaluations per trial of an ``n_timesteps`` budget, checked."""
        n_evaluations = self.n_evaluations if self.n_evaluations is not None else max(2, n_timesteps // 100_000)
        if n_evaluations < 1 or n_timesteps < n_evaluations:
            raise ValueError(f"--n-evaluations must lie in [1, n_timesteps={n_timesteps}], got {n_evaluations}.")
        return n_evaluations

    def check(self, n_eval_episodes: int) -> None:
        """Refuse settings that contradict each other, before the study opens."""
        if self.n_startup_trials < 0:
            raise ValueError(f"--n-startup-trials must be >= 0, got {self.n_startup_trials}.")
        optuna_objective.check_metric(self.metric, self.pruner, n_eval_episodes)
        if self.grid and self.sampler != "grid":
            raise ValueError("--grid is the search space of --sampler grid; pass --sampler grid with it.")


def load_trial_hyperparams(
    algo: str,
    study_name: str | None,
    storage: str | None,
    log_folder: str,
    trial_id: int,
    base: dict[str, Any],
    explicit_env_kwargs: dict[str, Any] | None = None,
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
    :param explicit_env_kwargs: the ``--env-kwargs`` given with ``--trial-id``: they override the study's
        env settings, which override the YAML's (a study run with ``--env-kwargs max_steps:300`` keeps them)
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
    studied_env_kwargs = matches[0].user_attrs.get("hyperparams", {}).get("env_kwargs") or {}
    base = {**base, "env_kwargs": {**base.get("env_kwargs", {}), **studied_env_kwargs, **(explicit_env_kwargs or {})}}
    if study.user_attrs.get("settings", {}).get("sampler") == "grid":
        return hyperparams_opt.apply_overrides(base, params)
    return hyperparams_opt.merge_hyperparams(base, hyperparams_opt.hyperparams_of_params(algo, params))
