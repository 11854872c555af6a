"""The zoo's experiment manager: rl_zoo3's ``ExperimentManager`` on PettingZoo parallel envs.

:class:`ZooExperimentManager` keeps rl_zoo3's steps and their names (``read_hyperparameters``,
``_preprocess_hyperparams``, ``create_log_folder``, ``create_envs``, ``_load_pretrained_agent``,
``create_callbacks``, ``learn``, ``save_trained_model``) and its run layout (``<log>/<algo>/<env>_<id>/`` with
``<env>.zip``, ``evaluations.npz`` and ``<env>/config.yml``, ``<env>/args.yml``), and overrides what a
multi-agent run needs: stacked or agents-as-envs vectorized envs, the metrics evaluation on the validation
seeds, resumable checkpoints with the replay buffer, the episode log, ``--resume`` and warm starts. It takes
explicit settings; ``zoo/train.py`` (:mod:`pemaddpg_zoo.train`) turns the command line into them.

The run's own record is ``<run>/config.yml`` (the resolved hyperparameters, seeds, evaluation settings,
versions, commit and command), which ``--resume``, ``-i`` and the evaluation scripts read.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
import yaml
from optuna.samplers import BaseSampler, GridSampler, QMCSampler
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

from pemaddpg_zoo import commandline, episodes, registry, runs, snapshots, warm_start
from pemaddpg_zoo.callbacks import (
    CsvWriter,
    EpisodeLogCallback,
    MetricsEvalCallback,
    RunProgressBarCallback,
    SnapshotCallback,
)
from pemaddpg_zoo.commandline import DEFAULT_EVAL_FREQ, EXIT_INTERRUPTED, redact_credentials
from pemaddpg_zoo.hyperparams import budget_of, create_model, resolve_hyperparams
from pemaddpg_zoo.optimize import SearchSettings, load_trial_hyperparams
from pemaddpg_zoo.optuna_storage import storage_url
from pemaddpg_zoo.runs import VALIDATION_SEED
from sb3_pemaddpg.common.checkpoints import resume_seed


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


@dataclass(frozen=True)
class TrialReference:
    """A stored Optuna trial whose hyperparameters a training uses (``--trial-id``).

    :param trial_id: the trial's number
    :param study_name: the study's name
    :param storage: the study's storage URL (``None``: the SQLite file in the log folder)
    """

    trial_id: int
    study_name: str | None
    storage: str | None = None


class ZooExperimentManager(ExperimentManager):
    """
    One training of a zoo algorithm on a PettingZoo parallel env, in rl_zoo3's run layout.

    :param algo: a name of :data:`~pemaddpg_zoo.registry.ALGOS`
    :param env_id: a name of :data:`~pemaddpg_zoo.registry.ENVS` or ``module:factory`` of a parallel env
    :param log_folder: the run folders go to ``<log_folder>/<algo>/<env>_<id>/``
    :param n_timesteps: environment steps (``<= 0``: the YAML's ``n_timesteps``; with ``trained_agent``, further
        steps)
    :param hyperparams: ``-params`` overrides over the YAML entry
    :param env_kwargs: env settings, merged key by key over the YAML's ``env_kwargs``
    :param config: the hyperparameter YAML (default ``hyperparams/<algo>.yml`` of this repository)
    :param seed: the training seed (``< 0``: a random one, below the validation block)
    :param n_envs: env copies (default: the YAML's ``n_envs``, else 1)
    :param eval_freq: evaluate on the validation seeds every N environment steps (``<= 0``: once at the end)
    :param n_eval_episodes: episodes per evaluation, one per validation seed
    :param n_eval_envs: env copies of the evaluations (default: one per episode)
    :param save_freq: SB3 model snapshot every N environment steps (``<= 0``: none)
    :param checkpoint_freq: resumable checkpoint every N environment steps (``None``: the default for
        off-policy algorithms, 0: off)
    :param keep_checkpoints: keep the checkpoints of a run that finished its budget
    :param trained_agent: train on from this model ``.zip`` (rl_zoo3's ``-i``)
    :param resume: continue an unfinished run from its latest checkpoint: its folder, a checkpoint folder, or
        its exp id
    :param warm_start_settings: warm-start from a demonstrator before learning (``--warm-start``)
    :param trial: train with a stored Optuna trial's hyperparameters
    :param search: the settings of :meth:`hyperparameters_optimization` (default: rl-zoo's)
    :param tensorboard_log: ``None``: no TensorBoard; ``""``: events in the run folder; else under
        ``<tensorboard_log>/<env>/``
    :param log_interval: SB3's ``log_interval`` (``-1``: the algorithm's default)
    :param save_replay_buffer: save the replay buffer beside the final model
    :param vec_env_type: ``"dummy"`` or ``"subproc"``
    :param device: the torch device
    :param show_progress: show a progress bar
    :param verbose: 0 quiet, 1 info, 2 debug
    :param num_threads: torch intra-op threads (``None``: the caller's setting)
    :param command_args: the command line's settings, written to ``<run>/<env>/args.yml`` (rl_zoo3's record)
    """

    def __init__(
        self,
        algo: str,
        env_id: str,
        log_folder: str = "logs",
        *,
        n_timesteps: int = -1,
        hyperparams: dict[str, Any] | None = None,
        env_kwargs: dict[str, Any] | None = None,
        config: str | None = None,
        seed: int = -1,
        n_envs: int | None = None,
        eval_freq: int = DEFAULT_EVAL_FREQ,
        n_eval_episodes: int = 20,
        n_eval_envs: int | None = None,
        save_freq: int = -1,
        checkpoint_freq: int | None = None,
        keep_checkpoints: bool = False,
        trained_agent: str = "",
        resume: str = "",
        warm_start_settings: warm_start.WarmStartSettings | None = None,
        trial: TrialReference | None = None,
        search: SearchSettings | None = None,
        tensorboard_log: str | None = None,
        log_interval: int = -1,
        save_replay_buffer: bool = False,
        vec_env_type: str = "dummy",
        device: str = "auto",
        show_progress: bool = False,
        verbose: int = 1,
        num_threads: int | None = None,
        command_args: dict[str, Any] | None = None,
    ):
        self.resume = resume
        self.resume_dir: Path | None = None
        self.checkpoint: Path | None = None
        self.previous_config: dict[str, Any] | None = None
        if resume:
            if trained_agent or hyperparams or env_kwargs or trial is not None:
                raise ValueError(
                    "--resume continues a run with its own settings: drop -i, -params, --env-kwargs, --trial-id."
                )
            self.resume_dir, self.checkpoint = runs.resume_target(resume, log_folder, algo, env_id)
            previous = runs.read_config(self.resume_dir / "config.yml")
            self.previous_config = previous
            # The run's own algorithm, task, seed, budget, env copies and evaluations.
            algo, env_id, seed = previous["algo"], previous["env"], previous["seed"]
            n_envs = previous["hyperparams"].get("n_envs")
            evaluation = previous.get("eval", {})
            eval_freq = evaluation.get("eval_freq", eval_freq)
            n_eval_episodes = evaluation.get("eval_episodes", n_eval_episodes)
            n_eval_envs = evaluation.get("n_eval_envs", n_eval_envs)
            if checkpoint_freq is None:
                checkpoint_freq = previous.get("checkpoint_freq")
            if save_freq < 0:
                save_freq = previous.get("save_freq", -1)
            keep_checkpoints = keep_checkpoints or previous.get("keep_checkpoints", False)
        self.spec: registry.AlgoSpec = registry.get_algo(algo)
        registry.get_env_factory(env_id)  # an unknown env id fails before anything is written
        if warm_start_settings is not None:
            warm_start_settings.check(algo, self.spec, continues=bool(trained_agent or resume))
        super().__init__(
            argparse.Namespace(**(command_args or {})),
            algo,
            env_id,
            log_folder,
            tensorboard_log="",
            n_timesteps=n_timesteps,
            eval_freq=eval_freq,
            n_eval_episodes=n_eval_episodes,
            save_freq=save_freq,
            hyperparams=hyperparams,
            env_kwargs=env_kwargs,
            trained_agent=trained_agent,
            seed=seed,
            log_interval=log_interval,
            save_replay_buffer=save_replay_buffer,
            verbose=verbose,
            vec_env_type=vec_env_type,
            device=device,
            config=config,
            show_progress=show_progress,
        )
        self.env_id = env_id
        self.run_env_name = registry.env_name(env_id)
        self.conf_file = config  # None: this repository's hyperparams/<algo>.yml (rl_zoo3 would look in its own)
        self.device_name = device
        self.zoo_vec_env_cls: type[VecEnv] = {"dummy": DummyVecEnv, "subproc": SubprocVecEnv}[vec_env_type]
        self.requested_n_envs = n_envs
        self.n_eval_envs = n_eval_envs or n_eval_episodes
        self.checkpoint_freq = runs.checkpoint_freq(checkpoint_freq, self.spec.cls)
        self.keep_checkpoints = keep_checkpoints
        self.warm_start_settings = warm_start_settings
        self.trial = trial
        self.search = search or SearchSettings()
        self._objective: Callable[[optuna.Trial], float] | None = None
        self.tensorboard_setting = tensorboard_log
        self.num_threads = num_threads
        self.command_args = command_args or {}
        self.source = ""
        self.run_dir = Path()
        self.env_fn: Callable = lambda: None
        self.per_step = 1
        self.budget = 0
        self.first_episode, self.wall_offset = 0, 0.0
        self.warm_start_record: dict[str, Any] | None = None
        self.demonstrator: Any = None
        self.train_env: VecEnv | None = None
        self.initial_timesteps = 0  # the model's step counter (SB3's, agent steps) when this segment starts
        self.initial_calls = 0
        self.metrics: dict[str, float] | None = None
        self.trained_agent_dir: Path | None = None
        self.trained_agent_config: dict[str, Any] | None = None
        self.eval_callback: MetricsEvalCallback | None = None
        self.checkpoint_callback: BaseCallback | None = None
        self.completed = False
        self.wall_time = 0.0
        self._allow_sigint: Callable[[], None] | None = None

    # rl_zoo3 asks gymnasium's registry what kind of env an id is; a PettingZoo env is none of those.
    @staticmethod
    def is_atari(env_id: str) -> bool:
        return False

    @staticmethod
    def is_minigrid(env_id: str) -> bool:
        return False

    # ------------------------------------------------------------------------------------------- the steps
    def setup_experiment(self) -> tuple[BaseAlgorithm, dict[str, Any]]:
        """
        Resolve the hyperparameters, create the run folder and envs, build or load the model, write the
        run's records and create the callbacks.

        :return: the model and the hyperparameters as recorded
        """
        if self.num_threads is not None:
            commandline.set_num_threads(self.num_threads)
        hyperparams, saved_hyperparams = self.read_hyperparameters()
        hyperparams, _, _, _ = self._preprocess_hyperparams(hyperparams)
        self.create_log_folder()
        env = self.create_envs(self.n_envs)
        if self.checkpoint is not None or self.continue_training:
            model = self._load_pretrained_agent(hyperparams, env)
        else:
            model = create_model(
                self.algo, env, hyperparams, self.seed, self.device_name, self._tensorboard_folder(), self.verbose
            )
            if self.warm_start_settings is not None:
                self.warm_start_record = warm_start.warm_start(
                    model,
                    self.demonstrator,
                    self.warm_start_settings,
                    self.spec,
                    self.env_fn,
                    self.n_envs,
                    self.seed,
                    self.verbose,
                )
        self.initial_timesteps = model.num_timesteps
        self.initial_calls = model.num_timesteps // model.n_envs  # SB3 calls a callback once per vectorized step
        if self.verbose > 0:
            done = model.num_timesteps // self.per_step
            left = f" ({self.budget // self.per_step:,} left from step {done:,})" if done else ""
            print(f"Budget: {self.n_timesteps:,} environment steps{left}", flush=True)
        self._save_config(saved_hyperparams)
        self.create_callbacks()
        return model, saved_hyperparams

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """
        The YAML entry of the env id (else ``default``), a stored trial's values, ``-params`` and
        ``--env-kwargs`` over it; a resumed run's or a trained agent's own ``config.yml`` instead of the YAML.

        :return: the hyperparameters (YAML form, ``env_kwargs`` a dict) and the same as recorded
        """
        base = None
        if self.previous_config is not None:
            base = self.previous_config.get("hyperparams")
        elif self.trained_agent:
            if not self.continue_training:
                raise FileNotFoundError(f"--trained-agent {self.trained_agent!r} must be an existing .zip model file.")
            self.trained_agent_dir = Path(self.trained_agent).parent
            if (self.trained_agent_dir / "config.yml").is_file():
                # The trained agent's own settings (env kwargs included), so that it trains on on the same task.
                self.trained_agent_config = runs.read_config(self.trained_agent_dir / "config.yml")
                base = self.trained_agent_config.get("hyperparams")
        hyperparams, self.source = resolve_hyperparams(
            self.algo, self.env_id, self.conf_file, self.custom_hyperparams, self.env_kwargs or None, base=base
        )
        if self.trial is not None:
            hyperparams = load_trial_hyperparams(
                self.algo,
                self.trial.study_name,
                self.trial.storage,
                self.log_folder,
                self.trial.trial_id,
                hyperparams,
                self.env_kwargs,
            )
            self.source += f" with trial {self.trial.trial_id} of study {self.trial.study_name!r}"
        if self.requested_n_envs is not None:
            hyperparams["n_envs"] = self.requested_n_envs
        recorded = runs.recorded_hyperparams(hyperparams)
        return hyperparams, recorded

    def _preprocess_hyperparams(
        self, hyperparams: dict[str, Any]
    ) -> tuple[dict[str, Any], Callable | None, list[BaseCallback], Callable | None]:
        """
        Settle the budget, env copies, seed and env of the run; check the env against the algorithm (and the
        warm start's demonstrator against the task) before anything is written.

        :param hyperparams: the resolved hyperparameters
        :return: the same (``create_model`` reads the zoo keys itself), and no env wrapper, hyperparameter
            callbacks or VecEnv wrapper (rl_zoo3's ``env_wrapper``/``callback`` keys are not zoo keys)
        """
        self.n_envs = int(hyperparams.get("n_envs", 1))
        if self.previous_config is not None:
            self.n_timesteps = int(self.previous_config["n_timesteps"])
        else:
            self.n_timesteps = budget_of(hyperparams, self.n_timesteps, self.source)
        self.seed = runs.training_seed(self.seed, self.n_envs)
        if self.eval_freq > 0:
            runs.validation_seeds(self.n_eval_episodes)  # a count the validation seeds cannot hold fails now
        self.env_kwargs = hyperparams["env_kwargs"]
        self.env_fn = registry.make_env_fn(self.env_id, self.env_kwargs)
        registry.check_env(self.spec, self.env_fn)  # an unknown env kwarg or an unsupported space: no empty run
        if self.warm_start_settings is not None:
            # Built now, so that a task without this demonstrator fails before the run folder is made.
            self.demonstrator = registry.DEMONSTRATORS[self.warm_start_settings.demonstrator](self.env_fn)
        if self.verbose > 0:
            recorded = runs.plain_data(runs.recorded_hyperparams(hyperparams))
            print(f"Hyperparameters from {self.source}:\n{yaml.safe_dump(recorded, sort_keys=True)}")
        return hyperparams, None, [], None

    def create_log_folder(self) -> None:
        """The next run folder (rl_zoo3's numbering), or a resumed run's own."""
        if self.resume_dir is not None:
            from sb3_pemaddpg.common.checkpoints import checkpoint_steps

            assert self.checkpoint is not None
            self.run_dir = self.resume_dir
            runs.move_monitor_files(self.run_dir, checkpoint_steps(self.checkpoint))
        else:
            self.run_dir = runs.new_run_dir(self.log_folder, self.algo, self.env_id)
        self.save_path = str(self.run_dir)
        self.params_path = str(self.run_dir / self.run_env_name)
        os.makedirs(self.params_path, exist_ok=True)

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        """
        The algorithm's vectorized env (stacked or agents-as-envs) of the task, with Monitor files in the run
        folder for training; evaluation envs play the validation seeds.

        :param n_envs: env copies
        :param eval_env: an evaluation env (validation seeds, no Monitor files)
        :param no_log: no Monitor files
        """
        if eval_env:
            return registry.make_vec_env_for(self.spec, self.env_fn, n_envs, seed=VALIDATION_SEED)
        env = registry.make_vec_env_for(
            self.spec,
            self.env_fn,
            n_envs,
            seed=self.seed,
            vec_env_cls=self.zoo_vec_env_cls,
            monitor_dir=None if no_log else str(self.run_dir),
        )
        self.per_step = registry.agents_per_step(self.spec, env)
        self.budget = self.n_timesteps * self.per_step
        self.train_env = env
        return env

    def _load_pretrained_agent(self, hyperparams: dict[str, Any], env: VecEnv) -> BaseAlgorithm:
        """
        ``--resume``: the checkpoint's model, buffers and budget left, the run's files cut to its step; ``-i``:
        the trained agent with its replay buffer and demonstrations, and a fresh seed.
        """
        load_kwargs: dict[str, Any] = dict(
            seed=self.seed, device=self.device_name, tensorboard_log=self._tensorboard_folder(), verbose=self.verbose
        )
        if self.checkpoint is not None:
            from sb3_pemaddpg.common.checkpoints import load_checkpoint

            if self.verbose > 0:
                print(f"Resuming {self.run_dir} from {self.checkpoint}")
            model, self.budget = load_checkpoint(self.spec.cls, self.checkpoint, env, **load_kwargs)
            steps = model.num_timesteps // self.per_step
            snapshots.set_aside_abandoned_branch(self.run_dir, runs.CHECKPOINT_DIR, steps)
            warm_start.reattach_demonstrator(model, self.previous_config, self.env_fn)
            self.first_episode, self.wall_offset = runs.copy_previous_episodes(self.run_dir, self.run_dir, steps)
            metrics_csv = self.run_dir / "eval_metrics.csv"
            runs.keep_rows_up_to(metrics_csv, metrics_csv, steps, episodes.EVAL_METRICS_COLUMNS)
            return model
        if self.verbose > 0:
            print(f"Loading the trained agent {self.trained_agent}")
        model = self.spec.cls.load(self.trained_agent, env=env, **load_kwargs)
        # The run's seed would replay the first segment's episodes and noise from step 0: a fresh one.
        model.set_random_seed(resume_seed(self.seed, model.num_timesteps))
        warm_start.reattach_demonstrator(model, self.trained_agent_config, self.env_fn)
        assert self.trained_agent_dir is not None
        buffer_path = self.trained_agent_dir / "replay_buffer.pkl"
        if buffer_path.is_file() and hasattr(model, "load_replay_buffer"):
            if self.verbose > 0:
                print(f"Loading the replay buffer {buffer_path}")
            model.load_replay_buffer(buffer_path)
        warm_start.restore_demonstrations(model, self.trained_agent_dir, self.verbose)
        self.first_episode, self.wall_offset = runs.copy_previous_episodes(
            self.trained_agent_dir, self.run_dir, model.num_timesteps // self.per_step
        )
        return model

    def _save_config(self, saved_hyperparams: dict[str, Any]) -> None:
        """
        The run's ``config.yml`` (a resumed run's gets the resume appended) and rl_zoo3's records in
        ``<run>/<env>/``: ``config.yml`` (the hyperparameters), ``args.yml`` (the settings of the command line,
        ``env_kwargs`` as resolved) and ``command.txt``.
        """
        steps = self.initial_timesteps // self.per_step
        if self.previous_config is not None:
            assert self.checkpoint is not None
            config = self.previous_config
            config["save_freq"] = self.save_freq  # a snapshot frequency given to the resume holds for the next one
            config["keep_checkpoints"] = self.keep_checkpoints
            resume = {"checkpoint": self.checkpoint.name, "num_timesteps": steps, **runs.git_commit()}
            config.setdefault("resumes", []).append({**resume, "command": commandline.command_line()})
        else:
            config = {
                "algo": self.algo,
                "env": self.env_id,
                "exp_id": int(self.run_dir.name.rsplit("_", 1)[1]),
                "seed": self.seed,
                "n_timesteps": self.n_timesteps,
                "hyperparams": saved_hyperparams,
                "hyperparams_source": self.source,
                "env_kwargs": self.env_kwargs,
                "fixed_kwargs": self.spec.fixed_kwargs,
                "env_kind": self.spec.env_kind,
                "eval": {
                    "eval_freq": self.eval_freq,
                    "eval_episodes": self.n_eval_episodes,
                    "n_eval_envs": self.n_eval_envs,
                    "validation_seed": VALIDATION_SEED,
                },
                "warm_start": self.warm_start_record,
                "checkpoint_freq": self.checkpoint_freq,
                "save_freq": self.save_freq,
                "keep_checkpoints": self.keep_checkpoints,
                "trained_agent": self.trained_agent or None,
                "initial_num_timesteps": steps,
                "versions": runs.package_versions(),
                **runs.git_commit(),
                "command": commandline.command_line(),
            }
        (self.run_dir / "config.yml").write_text(yaml.safe_dump(runs.plain_data(config), sort_keys=False))
        params = Path(self.params_path)
        zoo_hyperparams = runs.plain_data(config["hyperparams"])
        (params / "config.yml").write_text(yaml.safe_dump(zoo_hyperparams, sort_keys=True))
        args = {**self.command_args, "algo": self.algo, "env": self.env_id, "seed": self.seed}
        args["env_kwargs"] = self.env_kwargs
        # A storage URL may hold a password: args.yml keeps none (as the recorded command).
        args = {key: redact_credentials(value) if isinstance(value, str) else value for key, value in args.items()}
        (params / "args.yml").write_text(yaml.safe_dump(runs.plain_data(args), sort_keys=True))
        (params / "command.txt").write_text(commandline.command_line() + "\n")
        if self.verbose > 0:
            print(f"Log path: {self.run_dir}")

    def create_callbacks(self) -> None:
        """
        The episode log, the metrics evaluation on the validation seeds, resumable checkpoints, model snapshots
        and the progress bar; a resumed run's go on where the uninterrupted run's would be.
        """
        steps = self.initial_timesteps // self.per_step
        callbacks: list[BaseCallback] = [
            EpisodeLogCallback(self.run_dir / "episodes.csv", self.per_step, self.first_episode, self.wall_offset)
        ]
        if self.eval_freq > 0:
            self.eval_callback = MetricsEvalCallback(
                self.create_envs(self.n_eval_envs, eval_env=True),
                seed=VALIDATION_SEED,
                agents_per_step=self.per_step,
                n_eval_episodes=self.n_eval_episodes,
                eval_freq=max(self.eval_freq // self.n_envs, 1),
                best_model_save_path=str(self.run_dir),
                log_path=str(self.run_dir),
                deterministic=True,
                verbose=self.verbose,
            )
            if self.checkpoint is not None:
                self.eval_callback.restore(steps)
            callbacks.append(self.eval_callback)
        if self.checkpoint_freq > 0:
            from sb3_pemaddpg.common.checkpoints import ResumableCheckpointCallback

            # In env steps, as it names its checkpoints: it divides SB3's agent steps of agents-as-envs itself.
            self.checkpoint_callback = ResumableCheckpointCallback(
                self.checkpoint_freq, self.run_dir / runs.CHECKPOINT_DIR, verbose=self.verbose
            )
            callbacks.append(self.checkpoint_callback)
        if self.save_freq > 0:
            callbacks.append(
                SnapshotCallback(
                    max(self.save_freq // self.n_envs, 1),
                    str(self.run_dir),
                    agents_per_step=self.per_step,
                    name_prefix="rl_model",
                    save_replay_buffer=self.save_replay_buffer,
                    verbose=1,
                )
            )
        if self.checkpoint is not None:
            # SB3's evaluations and snapshots fire when their call count is a multiple of their frequency: count
            # the calls before the stop too, so that a resumed run evaluates and snapshots where the uninterrupted
            # run would.
            for callback in callbacks:
                callback.n_calls = self.initial_calls
        if self.show_progress:
            callbacks.append(RunProgressBarCallback(self.per_step))
        self.callbacks = callbacks

    def learn(self, model: BaseAlgorithm) -> None:
        """
        Train for the budget (a resumed run: what its checkpoint has left, so that the schedules go on); Ctrl-C
        stops it, to be saved by :meth:`save_trained_model`.
        """
        learn_kwargs: dict[str, Any] = {}
        if self.log_interval > -1:
            learn_kwargs["log_interval"] = self.log_interval
        start = time.perf_counter()
        try:
            model.learn(
                self.budget,
                callback=self.callbacks,
                reset_num_timesteps=self.checkpoint is None and not self.trained_agent,
                tb_log_name=self.algo,
                **learn_kwargs,
            )
            self.completed = True
        except KeyboardInterrupt:
            self._allow_sigint = commandline.defer_interrupts()
            print(
                "Interrupted: saving the model (further Ctrl-C ignored until saved); training_complete.json is "
                "not written.",
                flush=True,
            )
        finally:
            self.wall_time = time.perf_counter() - start
            for callback in self.callbacks:
                if not isinstance(callback, CheckpointCallback):
                    callback.on_training_end()  # flush and close the CSV files, also after Ctrl-C
            registry.close_vec_env(self.train_env)
            registry.close_vec_env(self.eval_callback.eval_env if self.eval_callback else None)

    def save_trained_model(self, model: BaseAlgorithm) -> None:
        """
        The final model (and replay buffer or demonstrations); an interrupted run's checkpoint; a finished
        run's final evaluation (when none ran during training) and ``training_complete.json``.
        """
        runs.save_model_files(model, self.run_dir, self.env_id, self.save_replay_buffer, self.verbose)
        if not self.completed:
            if self.checkpoint_callback is not None and model.num_timesteps > self.initial_timesteps:
                from sb3_pemaddpg.common.checkpoints import save_checkpoint

                # The stop is a checkpoint too: --resume loses none of the steps stored. It came in the middle of
                # a step, so the resume starts a fresh episode (with a fresh seed) instead of this one's state.
                path = save_checkpoint(model, self.run_dir / runs.CHECKPOINT_DIR, random_state=False)
                print(f"Checkpoint {path}: continue with python zoo/train.py --resume {self.run_dir}", flush=True)
            if self._allow_sigint is not None:
                self._allow_sigint()
            return
        self.metrics = self.final_metrics(model)
        steps = (model.num_timesteps - self.initial_timesteps) // self.per_step
        summary = {
            "num_timesteps": model.num_timesteps // self.per_step,
            # A resumed run's wall time includes the time to its checkpoint (a run trained on with -i: its own).
            "wall_time_s": round(self.wall_time + (self.wall_offset if self.checkpoint is not None else 0.0), 3),
            "steps_per_second": round(steps / max(self.wall_time, 1e-9), 3),
            "algo": self.algo,
            "env": self.env_id,
            "seed": self.seed,
        }
        (self.run_dir / "training_complete.json").write_text(json.dumps(summary, indent=2) + "\n")
        if not self.keep_checkpoints:  # the budget is done: nothing left to resume, and each holds a replay buffer
            snapshots.remove_finished_checkpoints(self.run_dir / runs.CHECKPOINT_DIR, self.verbose)
        print(f"Trained {steps} env steps in {self.wall_time:.1f} s ({summary['steps_per_second']:.1f} steps/s).")
        print(f"Evaluation at {int(self.metrics['timesteps'])} steps: {episodes.format_metrics(self.metrics)}")

    def final_metrics(self, model: BaseAlgorithm) -> dict[str, float]:
        """The last evaluation's aggregate, or (no evaluation during training) a final one on the validation
        seeds, written to ``eval_metrics.csv`` like the others."""
        metrics = self.eval_callback.last_aggregate if self.eval_callback is not None else None
        if metrics is None:
            seeds = runs.validation_seeds(self.n_eval_episodes)
            records = episodes.play_episodes(model, self.env_fn, seeds, spec=self.spec)
            metrics = {"timesteps": model.num_timesteps // self.per_step, **episodes.aggregate(records)}
            writer = CsvWriter(self.run_dir / "eval_metrics.csv", episodes.EVAL_METRICS_COLUMNS)
            writer.write(metrics)
            writer.close()
        return metrics

    def train(self) -> TrainResult:
        """The whole training: :meth:`setup_experiment`, :meth:`learn`, :meth:`save_trained_model`.

        :return: the run folder, model, whether it completed, and the last evaluation's metrics
        """
        model, _ = self.setup_experiment()
        self.learn(model)
        self.save_trained_model(model)
        return TrainResult(self.run_dir, model, self.completed, self.metrics)

    # ------------------------------------------------------------------------------ hyperparameter search
    def hyperparameters_optimization(self) -> optuna.Study:  # type: ignore[override]
        """
        Create or continue the study, run this worker's trials (each a model built from scratch on the task,
        evaluated on the validation seeds), write the report under ``<log>/<algo>/optuna_<study>/``.

        :return: the study (Ctrl-C: after the report of the finished trials, ``KeyboardInterrupt``)
        """
        from pemaddpg_zoo import hyperparams_opt, optuna_objective, optuna_study
        from pemaddpg_zoo.optimize import ZooTask

        if self.trained_agent or self.resume:
            raise ValueError("-optimize builds every trial's model from scratch; it does not go with -i/--resume.")
        if self.trial is not None:
            raise ValueError("--trial-id trains one trial's hyperparameters; it does not go with -optimize.")
        if self.num_threads is not None:
            commandline.set_num_threads(self.num_threads)
        search = self.search
        hyperparams, _ = self.read_hyperparameters()
        n_timesteps = budget_of(hyperparams, self.n_timesteps, self.source)
        task = ZooTask.of_hyperparams(self.algo, self.env_id, hyperparams, n_timesteps, self.device_name)
        n_evaluations = search.evaluations(task.n_timesteps)
        search.check(self.n_eval_episodes)
        grid = search.grid or {}
        if grid:
            task.check(hyperparams_opt.apply_overrides({}, {k: v[0] for k, v in grid.items()}), "--grid")
        seed = self.seed if self.seed >= 0 else None
        study_name = search.study_name or f"{self.algo}_{self.run_env_name}"
        settings = {
            "algo": self.algo,
            "env": self.env_id,
            "n_timesteps": task.n_timesteps,
            "metric": search.metric,
            "n_eval_episodes": self.n_eval_episodes,
            "n_evaluations": n_evaluations,
            "sampler": search.sampler,
            "grid": grid,
        }
        # What rl_zoo3's factories read of the manager: the sampler's seed (None: unseeded), TPE's random trials
        # and the median rule's warm-up (a third of the evaluations, after n_startup_trials trials).
        self.seed = seed  # type: ignore[assignment]
        self.n_startup_trials, self.n_evaluations = search.n_startup_trials, n_evaluations
        sampler, pruner = self._create_sampler(search.sampler), self._create_pruner(search.pruner)
        study = optuna_study.open_study(search.storage, self.log_folder, study_name, settings, sampler, pruner)
        if self.verbose:
            url = storage_url(search.storage.url, self.log_folder)
            print(
                f"Study {study_name!r} in {redact_credentials(url)}: {len(study.trials)} trials so far; "
                f"sampler {search.sampler}, pruner {search.pruner}, {n_evaluations} evaluations of "
                f"{self.n_eval_episodes} episodes per trial.",
                flush=True,
            )
        self._objective = optuna_objective.Objective(
            optuna_objective.sampled_setup(self.algo, task.base, seed, grid),
            task.builder(),
            task.n_timesteps,
            n_evaluations,
            self.n_eval_episodes,
            search.metric,
            search.optimization_log_path,
            self.verbose,
        )
        interrupted = optuna_study.run_study(
            study, self.objective, search.n_trials, search.max_total_trials, search.n_jobs
        )
        folder = os.path.join(self.log_folder, self.algo, f"optuna_{study_name}")
        title = f"Hyperparameter search: {self.algo} on {self.env_id}"
        report = optuna_study.write_report(study, folder, title, plots=search.plots)
        if self.verbose:
            counts = ", ".join(f"{n} {s}" for s, n in sorted(optuna_study.state_counts(study).items()))
            print(f"Trials: {counts}. Report: {report}", flush=True)
        if interrupted:  # after the report of the finished trials: train.py exits with 130
            raise KeyboardInterrupt
        return study

    def _create_sampler(self, sampler_method: str) -> BaseSampler:
        """rl_zoo3's samplers (``tpe``: multivariate TPE, whose default constant liar keeps parallel workers apart;
        ``random``), plus scrambled quasi-Monte Carlo (``qmc``) and the grid of ``--grid`` (``grid``)."""
        if sampler_method == "qmc":
            return QMCSampler(seed=self.seed, scramble=True, warn_independent_sampling=False)
        if sampler_method == "grid":
            if not self.search.grid:
                raise ValueError("--sampler grid needs the grid: --grid KEY=V1,V2 [KEY=V1,V2 ...].")
            return GridSampler(dict(self.search.grid), seed=self.seed)
        return super()._create_sampler(sampler_method)

    def objective(self, trial: optuna.Trial) -> float:
        """One trial of :meth:`hyperparameters_optimization`: its value (an error fails it, never prunes it)."""
        assert self._objective is not None, "objective() runs inside hyperparameters_optimization()"
        return self._objective(trial)

    def _tensorboard_folder(self) -> str | None:
        if self.tensorboard_setting is None:
            return None
        if self.tensorboard_setting == "":
            return str(self.run_dir)
        return os.path.join(self.tensorboard_setting, self.run_env_name)
