"""Checkpoints that let a long (PE-)MADDPG training survive a stop, and the resume that continues it."""

from __future__ import annotations

import json
import os
import pickle
import random
import shutil
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper, VecNormalize

from sb3_pemaddpg.common.agents_as_envs import agents_per_step

if TYPE_CHECKING:
    from sb3_pemaddpg.pemaddpg.pemaddpg import PEMADDPG

#: The files of one checkpoint folder (``vecnormalize.pkl``: SB3's ``VecNormalize.save``, as rl-zoo's; a warm
#: start's demonstrations are in ``replay_buffer_demonstrations.pkl``, ``demonstration_buffer.pkl`` before 0.2).
MODEL_FILE, REPLAY_FILE, DEMONSTRATIONS_FILE, RANDOM_STATE_FILE, PROGRESS_FILE, VEC_NORMALIZE_FILE = (
    "model.zip",
    "replay_buffer.pkl",
    "demonstration_buffer.pkl",
    "random_state.pkl",
    "progress.json",
    "vecnormalize.pkl",
)
_PREFIX = "checkpoint_"
#: The folder, beside the checkpoints, that a resume from an older checkpoint moves the newer ones into.
ABANDONED_PREFIX = "abandoned_at_"
#: What a checkpoint restores of the model's ``VecNormalize``: its statistics and settings as saved. Not its
#: last observation and reward, which the next step replaces; its running returns are an episode's state,
#: saved with the random streams.
_VEC_NORMALIZE_FIELDS = (
    "obs_rms",
    "ret_rms",
    "clip_obs",
    "clip_reward",
    "norm_obs",
    "norm_reward",
    "norm_obs_keys",
    "gamma",
    "epsilon",
    "training",
)
#: Attributes of an env wrapper that are not its episode's state: the wrapped env, Monitor's open CSV writer
#: and its wall-clock start.
_WRAPPER_FIELDS_NOT_SAVED = frozenset({"env", "results_writer", "t_start"})


class ResumableCheckpointCallback(BaseCallback):
    """
    At every multiple of ``save_freq`` env steps, write everything a training needs to continue: the model
    (networks, optimizers, noise sigma, step and episode counters, PER beta, the last observation), the replay
    buffer with its sum-tree and max priority, the demonstration buffer of a warm start, the ``VecNormalize``
    statistics, the random streams (see :func:`capture_random_state`) and the total budget. The checkpoint of
    step N is written once step N is complete (its transition stored, its noise update and its gradient steps
    done), at the start of the next rollout, so that a resumed run goes on exactly as the uninterrupted one.
    Each checkpoint is written to a temporary folder and renamed into place (atomic on one file system), so a
    stop while writing leaves the previous checkpoints intact; the last ``keep`` are kept.

    Steps are env steps, for every algorithm: on an agents-as-envs VecEnv (SB3's DDPG of
    :mod:`sb3_pemaddpg.ddpg`), whose sub-envs are agents, SB3 counts ``n_agents`` timesteps per env step
    (:func:`~sb3_pemaddpg.common.agents_as_envs.agents_per_step`). A training that starts at step N with
    checkpoints after N in ``save_path`` (a resume from an older checkpoint) moves those aside first
    (:func:`set_aside_newer_checkpoints`), so that the new branch neither overwrites nor mixes with them.

    :param save_freq: env steps between checkpoints (over all env copies)
    :param save_path: the folder of the ``checkpoint_<env steps>`` folders
    :param keep: how many recent checkpoints to keep
    :param verbose: 1 prints each checkpoint
    """

    def __init__(self, save_freq: int, save_path: str | Path, keep: int = 2, verbose: int = 0):
        super().__init__(verbose)
        if save_freq < 1:
            raise ValueError(f"save_freq must be >= 1, got {save_freq}.")
        if keep < 1:
            raise ValueError(f"keep must be >= 1, got {keep}.")
        self.save_freq, self.save_path, self.keep = save_freq, Path(save_path), keep
        self._per_step = 1
        self._last_saved = 0
        self._due = False

    def _on_training_start(self) -> None:
        self._per_step = agents_per_step(self.model.get_env())
        self._last_saved = self.num_timesteps // self._per_step
        self._due = False
        moved = set_aside_newer_checkpoints(self.save_path, self._last_saved)
        if moved is not None:
            print(f"Checkpoints after step {self._last_saved} (an abandoned branch) moved to {moved}")

    def _on_step(self) -> bool:
        # At each multiple of save_freq, so that a run resumed from a stop between two checkpoints (the one a
        # Ctrl-C writes) goes on checkpointing where the uninterrupted run would have. SB3 calls this before
        # it stores the step's transition: the checkpoint is written when the step is complete.
        env_steps = self.num_timesteps // self._per_step
        if env_steps // self.save_freq > self._last_saved // self.save_freq:
            self._last_saved = env_steps
            self._due = True
        return True

    def _on_rollout_start(self) -> None:
        if self._due:
            self._save(random_state=True)

    def _on_training_end(self) -> None:
        # A training that ran its budget ended on a complete step; one stopped by a callback returned before
        # storing its last transition, which the resume then replaces with a fresh episode.
        if self._due:
            self._save(random_state=self.model.num_timesteps >= self.model._total_timesteps)

    def _save(self, random_state: bool) -> None:
        self._due = False
        path = save_checkpoint(self.model, self.save_path, self.keep, random_state=random_state)
        if self.verbose:
            print(f"Checkpoint at {self.num_timesteps // self._per_step} env steps: {path}")


def save_checkpoint(model: Any, save_path: str | Path, keep: int = 2, random_state: bool = True) -> Path:
    """
    Write one checkpoint of ``model`` atomically, ``checkpoint_<env steps>``, and delete all but the ``keep``
    most recent. ``progress.json`` holds SB3's step counter and budget (agent steps on an agents-as-envs
    VecEnv) and the env steps.

    :param model: an off-policy model (PEMADDPG, MADDPG, SB3's DDPG) between two steps of ``learn()``
    :param save_path: the folder of the checkpoints
    :param keep: how many checkpoints to keep
    :param random_state: also save the random streams and the envs' episodes (:func:`capture_random_state`),
        so that the resume continues exactly; ``False`` for a stop in the middle of a step (the env stepped,
        its transition not stored), which the resume starts again from a reset with a fresh seed. Where the
        envs' state cannot be read (SubprocVecEnv, the agents-as-envs VecEnv), it is not saved either
    :return: the new checkpoint's folder
    """
    save_path = Path(save_path)
    save_path.mkdir(parents=True, exist_ok=True)
    per_step = agents_per_step(model.get_env())
    env_steps = model.num_timesteps // per_step
    final = save_path / f"{_PREFIX}{env_steps}"
    partial = save_path / f".partial_{_PREFIX}{env_steps}"
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir()
    model.save(partial / MODEL_FILE)
    model.save_replay_buffer(partial / REPLAY_FILE)  # a warm start's demonstrations beside it
    vec_normalize = model.get_vec_normalize_env()
    if vec_normalize is not None:
        vec_normalize.save(partial / VEC_NORMALIZE_FILE)
    if random_state and _dummy_vec_env(model.get_env()) is not None:
        with open(partial / RANDOM_STATE_FILE, "wb") as file:
            pickle.dump(capture_random_state(model), file)
    progress = {
        "num_timesteps": model.num_timesteps,
        "total_timesteps": model._total_timesteps,
        "env_steps": env_steps,
        "agents_per_step": per_step,
    }
    (partial / PROGRESS_FILE).write_text(json.dumps(progress))
    shutil.rmtree(final, ignore_errors=True)
    os.replace(partial, final)
    for old in list_checkpoints(save_path)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def list_checkpoints(save_path: str | Path) -> list[Path]:
    """
    :param save_path: the folder of the checkpoints
    :return: its complete checkpoints, oldest first
    """
    folders = [p for p in Path(save_path).glob(f"{_PREFIX}*") if (p / PROGRESS_FILE).exists()]
    return sorted(folders, key=checkpoint_steps)


def checkpoint_steps(checkpoint: str | Path) -> int:
    """
    :param checkpoint: a checkpoint folder, ``checkpoint_<env steps>``
    :return: its env steps (SB3's step counter divided by the agents per step of an agents-as-envs VecEnv)
    """
    return int(Path(checkpoint).name[len(_PREFIX) :])


def set_aside_newer_checkpoints(save_path: str | Path, env_steps: int, also: Iterable[Path] = ()) -> Path | None:
    """
    Move the checkpoints after ``env_steps`` out of the way of a run resumed at ``env_steps`` (they are an
    abandoned branch: the resumed run writes its own at those steps), into ``abandoned_at_<env_steps>/`` of
    ``save_path`` (``abandoned_at_<env_steps>_2/``... for a later resume at the same step). Nothing is deleted.

    :param save_path: the folder of the checkpoints
    :param env_steps: the step the run resumes at
    :param also: other files of the abandoned branch to move there with them (the run's model snapshots after
        ``env_steps``); moved only when they exist
    :return: the folder they were moved to, or ``None`` when there was nothing to move
    """
    save_path = Path(save_path)
    newer = [p for p in list_checkpoints(save_path) if checkpoint_steps(p) > env_steps]
    newer += [Path(p) for p in also if Path(p).exists()]
    if not newer:
        return None
    target = save_path / f"{ABANDONED_PREFIX}{env_steps}"
    suffix = 1
    while target.exists():
        suffix += 1
        target = save_path / f"{ABANDONED_PREFIX}{env_steps}_{suffix}"
    target.mkdir(parents=True)
    for path in newer:
        os.replace(path, target / path.name)
    return target


def remove_checkpoints(save_path: str | Path) -> list[Path]:
    """
    Delete the checkpoints of a run that finished its budget (nothing left to resume) and the partial ones of
    a stop while writing; the abandoned branches set aside by a resume (:func:`set_aside_newer_checkpoints`)
    are kept. ``save_path`` itself is removed once empty.

    :param save_path: the folder of the checkpoints
    :return: the checkpoint folders deleted
    """
    save_path = Path(save_path)
    if not save_path.is_dir():
        return []
    removed = sorted(save_path.glob(f"{_PREFIX}*")) + sorted(save_path.glob(f".partial_{_PREFIX}*"))
    for path in removed:
        shutil.rmtree(path)
    if not any(save_path.iterdir()):
        save_path.rmdir()
    return removed


def load_checkpoint(
    algo_class: type[PEMADDPG], checkpoint: str | Path, env: GymEnv, **load_kwargs: Any
) -> tuple[PEMADDPG, int]:
    """
    Load a checkpoint written by :class:`ResumableCheckpointCallback` (unpickling trusts the files).

    A checkpoint with its random streams (taken between two steps, on a DummyVecEnv) resumes exactly: the
    envs' episodes in progress, the random generators and the last observation are restored, and a resumed
    run ends with the parameters of the uninterrupted one (on the CPU, one thread). One without them (a stop
    in the middle of a step, or a SubprocVecEnv whose workers' state cannot be read back) starts from a reset
    of the envs, seeded with a fresh seed derived from the run's seed and step count
    (:func:`resume_seed`), so that the resumed segment never replays the first one's episodes and noise.

    The ``VecNormalize`` statistics and settings saved with the checkpoint (its running mean and variance of
    observations and returns, clipping, training flag) are put into the ``VecNormalize`` of ``env``.

    :param algo_class: ``PEMADDPG``, ``MADDPG`` or SB3's ``DDPG``
    :param checkpoint: a checkpoint folder, or the folder of checkpoints (then its latest is taken)
    :param env: the env to continue in, made like the run's own (the same number of copies, wrapped in a
        ``VecNormalize`` when the run's was: a fresh one, whose statistics the checkpoint's replace)
    :param load_kwargs: passed to ``algo_class.load`` (e.g. ``device``)
    :return: the model, with its buffers, and the steps left of its budget. Continue with
        ``model.learn(steps_left, reset_num_timesteps=False)``: SB3 then adds the steps done to the budget,
        so the learning-rate schedules and PER's beta go on from where they were
    """
    checkpoint = Path(checkpoint)
    if not (checkpoint / PROGRESS_FILE).exists():
        found = list_checkpoints(checkpoint)
        if not found:
            raise FileNotFoundError(f"No complete checkpoint in {checkpoint}.")
        checkpoint = found[-1]
    progress = json.loads((checkpoint / PROGRESS_FILE).read_text())
    exact = (checkpoint / RANDOM_STATE_FILE).exists() and _dummy_vec_env(env) is not None  # type: ignore[arg-type]
    model = algo_class.load(checkpoint / MODEL_FILE, env=env, force_reset=not exact, **load_kwargs)
    _restore_vec_normalize(model, checkpoint)
    model.load_replay_buffer(checkpoint / REPLAY_FILE)  # and the demonstrations saved beside it
    if (checkpoint / DEMONSTRATIONS_FILE).exists():  # where checkpoints before 0.2 kept them
        model.load_demonstration_buffer(checkpoint / DEMONSTRATIONS_FILE)
    if exact:
        with open(checkpoint / RANDOM_STATE_FILE, "rb") as file:
            restore_random_state(model, pickle.load(file))
    else:
        model.set_random_seed(resume_seed(model.seed, model.num_timesteps))
    return model, int(progress["total_timesteps"]) - model.num_timesteps


def _restore_vec_normalize(model: BaseAlgorithm, checkpoint: Path) -> None:
    """Put the checkpoint's ``VecNormalize`` statistics and settings into the model's ``VecNormalize``."""
    vec_normalize = model.get_vec_normalize_env()
    path = checkpoint / VEC_NORMALIZE_FILE
    if not path.exists():
        if vec_normalize is not None:
            warnings.warn(
                f"{checkpoint} has no {VEC_NORMALIZE_FILE} (written before the statistics were saved with each "
                "checkpoint, or by a run without VecNormalize): the env's VecNormalize statistics start anew.",
                stacklevel=3,
            )
        return
    if vec_normalize is None:
        raise ValueError(
            f"{checkpoint} was taken under VecNormalize ({VEC_NORMALIZE_FILE}): resume on an env wrapped in "
            "VecNormalize, as the run's own, or the model sees observations it never learnt on."
        )
    with open(path, "rb") as file:
        saved = pickle.load(file)
    if not isinstance(saved, VecNormalize):
        raise ValueError(f"{path} holds a {type(saved).__name__}, not SB3's VecNormalize.")
    if saved.observation_space != vec_normalize.observation_space:
        raise ValueError(
            f"{path} normalizes observations of {saved.observation_space}, the env's are "
            f"{vec_normalize.observation_space}: resume on an env made like the run's own."
        )
    for name in _VEC_NORMALIZE_FIELDS:
        if hasattr(saved, name):
            setattr(vec_normalize, name, getattr(saved, name))


def resume_seed(seed: int | None, num_timesteps: int) -> int:
    """
    :param seed: the run's seed (``None``: 0)
    :param num_timesteps: the steps done at the checkpoint
    :return: the seed of a resume that cannot restore the random streams: a function of both, so that
        each resume of a run gets its own episodes, and the same ones each time it is repeated
    """
    return int(np.random.SeedSequence([seed or 0, num_timesteps]).generate_state(1)[0])


def _dummy_vec_env(env: VecEnv | None) -> DummyVecEnv | None:
    """The DummyVecEnv under ``env``'s VecEnv wrappers, or ``None`` (another VecEnv, or no env)."""
    while isinstance(env, VecEnvWrapper):
        env = env.venv
    return env if isinstance(env, DummyVecEnv) else None


def _wrapper_chain(env: gym.Env) -> list[gym.Env]:
    """``env``, the envs it wraps, down to the unwrapped one (the last)."""
    chain = [env]
    while isinstance(chain[-1], gym.Wrapper):
        chain.append(chain[-1].env)
    return chain


def capture_random_state(model: BaseAlgorithm) -> dict[str, Any]:
    """
    Everything random that a training's next steps draw from, with the envs' episodes in progress: Python's,
    NumPy's and torch's global generators (SB3's buffers and the exploration noise sample NumPy's), the
    action space's generator (the random warm-up), and every env copy of the model's DummyVecEnv, pickled
    (its own generators and its episode) with its wrappers' episode state (Monitor's rewards so far) and the
    running returns of a ``VecNormalize`` (its statistics are saved apart, see :func:`save_checkpoint`).

    :param model: a model on a DummyVecEnv, between two steps of ``learn()``
    :return: the state, for :func:`restore_random_state`
    """
    vec_env = _dummy_vec_env(model.get_env())
    if vec_env is None:
        raise ValueError("The random state of the envs can only be read from a DummyVecEnv.")
    envs = []
    for env in vec_env.envs:
        chain = _wrapper_chain(env)
        wrappers = [{k: v for k, v in vars(w).items() if k not in _WRAPPER_FIELDS_NOT_SAVED} for w in chain[:-1]]
        envs.append({"unwrapped": chain[-1], "wrappers": wrappers})
    vec_normalize = model.get_vec_normalize_env()
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": th.get_rng_state(),
        "torch_cuda": th.cuda.get_rng_state_all() if th.cuda.is_available() else [],
        "action_space": model.action_space.np_random.bit_generator.state,
        "envs": envs,
        "vec_normalize_returns": None if vec_normalize is None else vec_normalize.returns.copy(),
    }


def restore_random_state(model: BaseAlgorithm, state: dict[str, Any]) -> None:
    """
    Put back what :func:`capture_random_state` saved, into ``model`` and its DummyVecEnv (made like the
    saved one: the same wrappers and number of copies).

    :param model: the loaded model, with its env
    :param state: the saved state
    """
    vec_env = _dummy_vec_env(model.get_env())
    if vec_env is None or len(vec_env.envs) != len(state["envs"]):
        raise ValueError(
            f"The checkpoint holds {len(state['envs'])} env copies of a DummyVecEnv; resume it on a DummyVecEnv "
            "with as many copies (the run's own settings)."
        )
    for index, saved in enumerate(state["envs"]):
        chain = _wrapper_chain(vec_env.envs[index])
        if len(chain) - 1 != len(saved["wrappers"]):
            raise ValueError(
                f"Env copy {index} has {len(chain) - 1} wrappers, the checkpoint's had {len(saved['wrappers'])}: "
                "resume on an env made like the run's own."
            )
        for wrapper, fields in zip(chain[:-1], saved["wrappers"]):
            vars(wrapper).update(fields)
        if len(chain) == 1:
            vec_env.envs[index] = saved["unwrapped"]
        else:
            chain[-2].env = saved["unwrapped"]  # type: ignore[attr-defined]
    # Seeds pending for the next reset(): the restored envs carry their own generators.
    vec_env._seeds = [None] * vec_env.num_envs
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    th.set_rng_state(state["torch"])
    if state["torch_cuda"] and th.cuda.is_available():
        th.cuda.set_rng_state_all(state["torch_cuda"])
    model.action_space.np_random.bit_generator.state = state["action_space"]
    vec_normalize = model.get_vec_normalize_env()
    # The discounted returns of the episodes in progress, which the next steps' return statistics update with.
    if vec_normalize is not None and state.get("vec_normalize_returns") is not None:
        vec_normalize.returns = state["vec_normalize_returns"].copy()
