"""rl_zoo3's own train() on PE-MADDPG and MADDPG (``python -m pemaddpg_zoo.rl_zoo3_train``)."""

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

from pemaddpg_zoo.hyperparams import HYPERPARAMS_DIR
from pemaddpg_zoo.rl_zoo3_train import register, with_default_conf_file
from sb3_pemaddpg import MADDPG

ROOT = Path(__file__).resolve().parents[1]


def test_the_default_conf_file_is_the_repositorys():
    argv = ["--algo", "pemaddpg", "--env", "urban_inspection_v1"]
    assert with_default_conf_file(argv) == [*argv, "--conf-file", str(HYPERPARAMS_DIR / "pemaddpg.yml")]
    given = ["--algo", "maddpg", "-conf", "mine.yml"]
    assert with_default_conf_file(given) == given
    assert with_default_conf_file(["--algo", "ppo"]) == ["--algo", "ppo"]  # rl_zoo3's own algos: its own files


def test_registered_envs_are_the_stacked_tasks():
    register()
    register()  # twice: no error
    import rl_zoo3.utils

    assert rl_zoo3.utils.ALGOS["maddpg"] is MADDPG
    env = gym.make("urban_inspection_v1", max_steps=20)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, 105) and env.action_space.shape == (3, 3)
    env.close()


@pytest.mark.slow
def test_rl_zoo3_trains_maddpg_and_saves_a_model_that_loads(tmp_path):
    command = [
        sys.executable,
        "-m",
        "pemaddpg_zoo.rl_zoo3_train",
        "--algo",
        "maddpg",
        "--env",
        "urban_inspection_v1",
        "-n",
        "300",
        "--seed",
        "3",
        "--eval-freq",
        "-1",
        "--num-threads",
        "1",
        "-f",
        str(tmp_path),
        "-params",
        "learning_starts:100",
        "policy_kwargs:dict(net_arch=[32, 32])",
    ]
    result = subprocess.run(command, capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    run = tmp_path / "maddpg" / "urban_inspection_v1_1"
    model = MADDPG.load(run / "urban_inspection_v1.zip", device="cpu")
    assert model.num_timesteps == 300 and model.learning_starts == 100
    assert model.policy_kwargs["net_arch"] == [32, 32]  # the -params override over the YAML's [256, 256]
    args = dict(yaml.unsafe_load((run / "urban_inspection_v1" / "args.yml").read_text()))
    assert args["conf_file"] == str(HYPERPARAMS_DIR / "maddpg.yml")
    obs = np.zeros((3, 105), np.float32)
    assert model.predict(obs, deterministic=True)[0].shape == (3, 3)
