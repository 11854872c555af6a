"""Rendering: rgb_array frames and the trajectory PNG / GIF."""

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from urban_uav import ScriptedPlanner, urban_inspection_v0
from urban_uav.render import save_trajectory_gif, save_trajectory_png


@pytest.fixture(scope="module")
def finished_env():
    env = urban_inspection_v0.parallel_env(render_mode="rgb_array", max_steps=60)
    planner = ScriptedPlanner(env)
    obs, _ = env.reset(seed=1)
    while env.agents:
        obs, *_ = env.step(planner.act(obs))
    return env


def test_rgb_array_frame(finished_env):
    frame = finished_env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 5  # something was drawn
    assert urban_inspection_v0.parallel_env().render() is None  # no render mode: nothing


@pytest.mark.slow
def test_trajectory_png_and_gif(finished_env, tmp_path):
    from PIL import Image

    png = save_trajectory_png(finished_env, tmp_path / "traj.png", dpi=50)
    with Image.open(png) as im:
        assert im.format == "PNG" and im.size[0] > im.size[1] > 100
    gif = save_trajectory_gif(finished_env.history, tmp_path / "traj.gif", frames=3, dpi=40)
    with Image.open(gif) as im:
        assert im.format == "GIF" and im.n_frames == 3


def test_render_needs_an_episode(tmp_path):
    with pytest.raises(ValueError, match="episode"):
        save_trajectory_png(urban_inspection_v0.parallel_env(), tmp_path / "x.png")
