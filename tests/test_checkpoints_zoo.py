"""Consistent checkpoints: VecNormalize statistics, abandoned branches, env steps of agents-as-envs, and a finished
run's checkpoints (removed unless ``--keep-checkpoints``)."""

import json
import pickle

import numpy as np
import pytest
import torch as th
import yaml
from stable_baselines3 import DDPG
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from pemaddpg_zoo import callbacks, registry, runs, snapshots, train
from sb3_pemaddpg import PEMADDPG
from sb3_pemaddpg.common.checkpoints import (
    PROGRESS_FILE,
    VEC_NORMALIZE_FILE,
    ResumableCheckpointCallback,
    list_checkpoints,
    load_checkpoint,
)
from sb3_pemaddpg.common.env_adapter import make_stacked_vec_env
from sb3_pemaddpg.common.probe_envs import TargetActionProbe
from sb3_pemaddpg.ddpg import make_ddpg_baseline

TOTAL, EVERY = 300, 100
SMALL = dict(learning_starts=40, batch_size=16, buffer_size=1000, policy_kwargs=dict(net_arch=[16, 16]))


def make_normalized_env() -> VecNormalize:
    # Episodes of 7 steps on 2 copies (checkpoints fall inside episodes); clip_obs not SB3's default, so that a
    # resume which kept the fresh wrapper's settings shows.
    env = make_stacked_vec_env(lambda: TargetActionProbe(n_agents=2, obs_dim=3, episode_length=7), n_envs=2, seed=3)
    # PE-MADDPG refuses norm_reward (it would normalize the team reward only).
    return VecNormalize(env, norm_obs=True, norm_reward=False, clip_obs=5.0)


def parameters(model) -> dict[str, th.Tensor]:
    return {name: value.detach().clone() for name, value in model.policy.state_dict().items()}


# -------------------------------------------------------------------------------------------- VecNormalize
def test_vecnormalize_statistics_are_saved_and_restored_with_each_checkpoint(tmp_path):
    model = PEMADDPG(make_normalized_env(), seed=0, device="cpu", **SMALL)
    model.learn(TOTAL, callback=ResumableCheckpointCallback(EVERY, tmp_path, keep=10))
    expected, final_rms = parameters(model), model.get_vec_normalize_env().obs_rms
    with open(tmp_path / "checkpoint_100" / VEC_NORMALIZE_FILE, "rb") as file:
        saved = pickle.load(file)
    assert saved.obs_rms.count > 100  # the statistics of step 100, not of a fresh wrapper

    resumed, steps_left = load_checkpoint(PEMADDPG, tmp_path / "checkpoint_100", make_normalized_env(), device="cpu")
    restored = resumed.get_vec_normalize_env()
    assert restored is not None and restored.training and restored.clip_obs == 5.0
    np.testing.assert_array_equal(restored.obs_rms.mean, saved.obs_rms.mean)
    np.testing.assert_array_equal(restored.obs_rms.var, saved.obs_rms.var)
    assert restored.obs_rms.count == saved.obs_rms.count

    # The resumed run goes on as the uninterrupted one.
    resumed.learn(steps_left, reset_num_timesteps=False)
    np.testing.assert_array_equal(resumed.get_vec_normalize_env().obs_rms.mean, final_rms.mean)
    np.testing.assert_array_equal(resumed.get_vec_normalize_env().obs_rms.var, final_rms.var)
    got = parameters(resumed)
    for key in expected:
        assert th.equal(got[key], expected[key]), f"{key} differs from the uninterrupted run's"


def test_an_exact_resume_restores_the_running_returns_of_a_reward_normalizing_vecnormalize(tmp_path):
    # SB3's own DDPG on a DummyVecEnv (PE-MADDPG refuses norm_reward): Pendulum's 200-step episodes are in
    # progress at the checkpoint, so the returns that update the reward statistics are too.
    def make_env() -> VecNormalize:
        return VecNormalize(make_vec_env("Pendulum-v1", n_envs=2, seed=1), norm_reward=True, gamma=0.9)

    kwargs = dict(learning_starts=20, batch_size=16, buffer_size=1000, policy_kwargs=dict(net_arch=[8]))
    model = DDPG("MlpPolicy", make_env(), seed=0, device="cpu", **kwargs)
    model.learn(200, callback=ResumableCheckpointCallback(100, tmp_path, keep=10))
    resumed, steps_left = load_checkpoint(DDPG, tmp_path / "checkpoint_100", make_env(), device="cpu")
    resumed.learn(steps_left, reset_num_timesteps=False)
    expected, got = model.get_vec_normalize_env().ret_rms, resumed.get_vec_normalize_env().ret_rms
    assert got.count == expected.count and np.array_equal(got.var, expected.var)
    for key, value in parameters(model).items():
        assert th.equal(parameters(resumed)[key], value), f"{key} differs from the uninterrupted run's"


def test_a_checkpoint_taken_under_vecnormalize_refuses_an_env_without_it(tmp_path):
    model = PEMADDPG(make_normalized_env(), seed=0, device="cpu", **SMALL)
    model.learn(50, callback=ResumableCheckpointCallback(50, tmp_path))
    with pytest.raises(ValueError, match="taken under VecNormalize"):
        load_checkpoint(PEMADDPG, tmp_path, make_normalized_env().venv, device="cpu")


# ------------------------------------------------------------------------------------ abandoned branches
class StopAt(BaseCallback):
    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = steps

    def _on_step(self) -> bool:
        return self.num_timesteps < self.steps


def test_resuming_from_an_older_checkpoint_moves_the_newer_ones_aside(tmp_path, capsys):
    model = PEMADDPG(make_normalized_env().venv, seed=0, device="cpu", **SMALL)
    model.learn(TOTAL, callback=ResumableCheckpointCallback(EVERY, tmp_path, keep=10))
    abandoned_300 = (tmp_path / "checkpoint_300" / PROGRESS_FILE).read_text()

    resumed, _ = load_checkpoint(PEMADDPG, tmp_path / "checkpoint_100", make_normalized_env().venv, device="cpu")
    resumed.learn(150, reset_num_timesteps=False, callback=ResumableCheckpointCallback(EVERY, tmp_path, keep=10))
    assert [p.name for p in list_checkpoints(tmp_path)] == ["checkpoint_100", "checkpoint_200"]
    # The abandoned branch's checkpoints, intact, beside the new branch's; the move is said.
    aside = tmp_path / "abandoned_at_100"
    assert sorted(p.name for p in aside.iterdir()) == ["checkpoint_200", "checkpoint_300"]
    assert (aside / "checkpoint_300" / PROGRESS_FILE).read_text() == abandoned_300
    assert f"moved to {aside}" in capsys.readouterr().out


# -------------------------------------------------------------------------------------- the zoo: train.py
ENV_KWARGS = ["--env-kwargs", "max_steps:50"]
OFF_POLICY = ["policy_kwargs:dict(net_arch=[8])", "buffer_size:1000", "batch_size:16", "learning_starts:20"]


def tiny_args(algo: str, log_folder, n_timesteps: int, *extra: str) -> list[str]:
    common = ["-f", str(log_folder), "--seed", "0", "--verbose", "0", "--eval-freq", "-1", "--eval-episodes", "1"]
    return ["--algo", algo, "-n", str(n_timesteps), *common, *ENV_KWARGS, "-params", *OFF_POLICY, *extra]


def _crash_at(monkeypatch, steps: int) -> None:
    """Make the training crash once it has done ``steps`` env steps (nothing saved but the periodic checkpoints)."""
    original = callbacks.EpisodeLogCallback._on_step

    def crash(self):
        if self.num_timesteps // self.agents_per_step >= steps:
            raise RuntimeError("crash")
        return original(self)

    monkeypatch.setattr(callbacks.EpisodeLogCallback, "_on_step", crash)


@pytest.mark.slow
def test_train_resume_from_an_older_checkpoint_moves_the_later_checkpoints_and_snapshots_aside(
    tmp_path, monkeypatch, capsys
):
    _crash_at(monkeypatch, 170)
    with pytest.raises(RuntimeError):
        train.main(tiny_args("maddpg", tmp_path, 200, "--checkpoint-freq", "50", "--save-freq", "50"))
    run_dir = tmp_path / "maddpg" / f"{registry.DEFAULT_ENV}_1"
    checkpoints = run_dir / runs.CHECKPOINT_DIR
    assert [p.name for p in list_checkpoints(checkpoints)] == ["checkpoint_100", "checkpoint_150"]
    monkeypatch.undo()
    capsys.readouterr()

    resumed = train.main(["--resume", str(checkpoints / "checkpoint_100"), "--verbose", "0", "--keep-checkpoints"])
    assert resumed.completed and resumed.model.num_timesteps == 200
    aside = checkpoints / "abandoned_at_100"
    assert sorted(p.name for p in aside.iterdir()) == ["checkpoint_150", "rl_model_150_steps.zip"]
    assert f"moved to {aside}" in capsys.readouterr().out
    # The new branch's own, at the uninterrupted run's steps.
    assert [p.name for p in list_checkpoints(checkpoints)] == ["checkpoint_150", "checkpoint_200"]
    assert snapshots.snapshot_steps(run_dir) == [50, 100, 150, 200]


def test_a_finished_run_removes_its_checkpoints_unless_asked_to_keep_them(tmp_path, capsys):
    removed = train.main(tiny_args("maddpg", tmp_path / "removed", 100, "--checkpoint-freq", "50", "--verbose", "1"))
    assert removed.completed and not (removed.run_dir / runs.CHECKPOINT_DIR).exists()
    assert "Removed the checkpoints of the finished run" in capsys.readouterr().out
    assert yaml.safe_load((removed.run_dir / "config.yml").read_text())["keep_checkpoints"] is False
    # Said as a finished run, not as a folder without checkpoints.
    with pytest.raises(ValueError, match="finished its training"):
        train.main(["--resume", str(removed.run_dir)])

    kept = train.main(tiny_args("maddpg", tmp_path / "kept", 100, "--checkpoint-freq", "50", "--keep-checkpoints"))
    assert [p.name for p in list_checkpoints(kept.run_dir / runs.CHECKPOINT_DIR)] == ["checkpoint_50", "checkpoint_100"]
    assert yaml.safe_load((kept.run_dir / "config.yml").read_text())["keep_checkpoints"] is True
    capsys.readouterr()
    with pytest.raises(SystemExit):
        train.parse_args(["--help"])
    assert "--keep-checkpoints" in capsys.readouterr().out


def test_a_resumed_run_keeps_the_runs_keep_checkpoints_setting(tmp_path, monkeypatch):
    _crash_at(monkeypatch, 70)
    with pytest.raises(RuntimeError):
        train.main(tiny_args("maddpg", tmp_path, 100, "--checkpoint-freq", "50", "--keep-checkpoints"))
    monkeypatch.undo()
    run_dir = tmp_path / "maddpg" / f"{registry.DEFAULT_ENV}_1"
    resumed = train.main(["--resume", str(run_dir), "--verbose", "0"])
    assert resumed.completed
    assert [p.name for p in list_checkpoints(run_dir / runs.CHECKPOINT_DIR)] == ["checkpoint_50", "checkpoint_100"]
    # A finished run has nothing to resume, said as such even though its checkpoints were kept or removed.
    with pytest.raises(ValueError, match="finished its training"):
        train.main(["--resume", str(run_dir)])


# ----------------------------------------------------------------------- DDPG's agents-as-envs: env steps
def test_ddpg_checkpoints_are_named_and_scheduled_in_env_steps(tmp_path):
    model = make_ddpg_baseline(
        lambda: TargetActionProbe(n_agents=3, obs_dim=2, episode_length=5),
        n_copies=2,
        seed=0,
        learning_starts=20,
        batch_size=16,
        buffer_size=2000,
        policy_kwargs=dict(net_arch=[8]),
    )
    per_step = 3  # SB3 counts one timestep per agent: 3 per env step
    stop = StopAt(130 * per_step)
    model.learn(200 * per_step, callback=CallbackList([stop, ResumableCheckpointCallback(50, tmp_path, keep=10)]))
    assert [p.name for p in list_checkpoints(tmp_path)] == ["checkpoint_50", "checkpoint_100"]
    progress = json.loads((tmp_path / "checkpoint_100" / PROGRESS_FILE).read_text())
    assert progress["env_steps"] == 100 and progress["num_timesteps"] == 100 * per_step

    resumed, steps_left = load_checkpoint(DDPG, tmp_path / "checkpoint_50", model.get_env(), device="cpu")
    assert resumed.num_timesteps == 50 * per_step and steps_left == 150 * per_step


@pytest.mark.slow
def test_train_ddpg_checkpoints_count_env_steps(tmp_path):
    result = train.main(tiny_args("ddpg", tmp_path, 100, "--checkpoint-freq", "50", "--keep-checkpoints"))
    checkpoints = result.run_dir / runs.CHECKPOINT_DIR
    assert [p.name for p in list_checkpoints(checkpoints)] == ["checkpoint_50", "checkpoint_100"]
    per_step = result.model.num_timesteps // 100
    assert per_step > 1  # agents-as-envs: SB3's counter is in agent steps, the names are not
    assert json.loads((checkpoints / "checkpoint_100" / PROGRESS_FILE).read_text())["num_timesteps"] == 100 * per_step
