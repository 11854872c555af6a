"""rl_zoo3's own tools on a run that ``zoo/train.py`` trained: ``plots.all_plots``, ``enjoy``, ``record_video``."""

import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

from pemaddpg_zoo.rl_zoo3_tools import STACKED_ALGOS, register
from sb3_pemaddpg import MADDPG

ROOT = Path(__file__).resolve().parents[1]
ENV = "urban_inspection_v2"


def test_registered_algos_and_envs_are_the_stacked_ones():
    register()
    register()  # twice: no error
    import rl_zoo3.utils

    assert rl_zoo3.utils.ALGOS["maddpg"] is MADDPG and "maddpg_per" in rl_zoo3.utils.ALGOS
    assert "ddpg" not in STACKED_ALGOS and "mappo" not in STACKED_ALGOS  # agents-as-envs: not rl_zoo3's env
    assert rl_zoo3.utils.ALGOS["ddpg"].__module__.startswith("stable_baselines3")  # rl_zoo3's own DDPG kept
    env = gym.make(ENV, max_steps=20)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, 105) and env.action_space.shape == (3, 3)
    env.close()


def _run(*args: str, cwd: Path) -> str:
    result = subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=cwd, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result.stdout


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory) -> Path:
    """A short MADDPG run of zoo/train.py with two evaluations (rl_zoo3's layout)."""
    logs = tmp_path_factory.mktemp("logs")
    _run(
        str(ROOT / "zoo" / "train.py"),
        *("--algo", "maddpg", "--env", ENV, "-n", "400", "--seed", "3", "--num-threads", "1"),
        *("--eval-freq", "200", "--eval-episodes", "2", "-f", str(logs), "--env-kwargs", "max_steps:100"),
        *("-params", "learning_starts:100", "policy_kwargs:dict(net_arch=[32, 32])"),
        cwd=ROOT,
    )
    return logs


@pytest.mark.slow
def test_the_run_has_rl_zoo3s_layout(trained_run):
    run = trained_run / "maddpg" / f"{ENV}_1"
    model = MADDPG.load(run / f"{ENV}.zip", device="cpu")
    assert model.num_timesteps == 400 and model.policy_kwargs["net_arch"] == [32, 32]
    saved = yaml.safe_load((run / ENV / "config.yml").read_text())
    assert saved["learning_starts"] == 100 and saved["env_kwargs"] == {"max_steps": 100}
    args = yaml.safe_load((run / ENV / "args.yml").read_text())
    assert args["env_kwargs"] == {"max_steps": 100} and args["algo"] == "maddpg" and args["seed"] == 3
    evaluations = np.load(run / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [200, 400]
    assert evaluations["successes"].shape == evaluations["results"].shape == (2, 2)


@pytest.mark.slow
def test_rl_zoo3_all_plots_reads_the_run(trained_run, tmp_path):
    out = _run(
        "-m",
        "rl_zoo3.plots.all_plots",
        *("-a", "maddpg", "-e", ENV, "-f", str(trained_run), "--no-display", "-k", "successes"),
        *("-o", str(tmp_path / "plots")),
        cwd=tmp_path,
    )
    assert ENV in out and "MADDPG" in out
    results = pickle.loads((tmp_path / "plots.pkl").read_bytes())
    curve = results[ENV][f"MADDPG-{trained_run}"]
    assert curve["timesteps"].tolist() == [200, 400]
    assert np.all((curve["mean"] >= 0) & (curve["mean"] <= 1))  # a success rate, read from the run's evaluations


@pytest.mark.slow
def test_enjoy_plays_the_trained_model(trained_run, tmp_path):
    out = _run(
        "-m",
        "pemaddpg_zoo.enjoy",
        *("--algo", "maddpg", "--env", ENV, "-f", str(trained_run), "--exp-id", "1", "--no-render", "-n", "150"),
        *("--env-kwargs", "max_steps:100"),
        cwd=tmp_path,
    )
    assert f"Loading {trained_run / 'maddpg' / f'{ENV}_1' / f'{ENV}.zip'}" in out
    assert "Episode Length 100" in out and "Success rate" in out


@pytest.mark.slow
def test_record_video_writes_a_video(trained_run, tmp_path):
    _run(
        "-m",
        "pemaddpg_zoo.record_video",
        *("--algo", "maddpg", "--env", ENV, "-f", str(trained_run), "--exp-id", "1", "-n", "20"),
        *("-o", str(tmp_path / "videos"), "--env-kwargs", "max_steps:100"),
        cwd=tmp_path,
    )
    (video,) = (tmp_path / "videos").glob("*.mp4")
    assert video.stat().st_size > 1000
