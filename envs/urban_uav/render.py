"""Drawing the task with matplotlib (Agg): live frames, trajectory PNGs and GIFs.

matplotlib is imported inside the functions, so ``import urban_uav`` never needs it
(install the ``[render]`` extra to draw).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from urban_uav.history import EpisodeHistory

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["close_figure", "render_frame", "save_trajectory_gif", "save_trajectory_png", "show_frame"]

_COLORS = (
    "tab:red",
    "tab:blue",
    "tab:green",
    "tab:orange",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
)


def _history(source: Any) -> EpisodeHistory:
    history = (
        source if isinstance(source, EpisodeHistory) else getattr(getattr(source, "unwrapped", source), "history", None)
    )
    if history is None or not history.positions:
        raise ValueError("no episode recorded: pass an env after reset()/step() or an EpisodeHistory")
    return history


def _new_figure(size: tuple[float, float], dpi: int) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=size, dpi=dpi)


def _box_faces(lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    corners = np.array(
        [[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0], [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]]
    )
    idx = ([0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7])
    return [corners[list(i)] for i in idx]


def _draw_3d(ax: Any, h: EpisodeHistory, upto: int) -> None:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    faces = [f for lo, hi in zip(h.city.box_min, h.city.box_max) for f in _box_faces(lo, hi)]
    if faces:
        ax.add_collection3d(Poly3DCollection(faces, facecolor="0.7", edgecolor="0.45", linewidth=0.3, alpha=0.35))
    p = np.stack(h.positions[: upto + 1])
    for i, name in enumerate(h.agents):
        c = _COLORS[i % len(_COLORS)]
        ax.plot(p[:, i, 0], p[:, i, 1], p[:, i, 2], color=c, lw=1.2, label=name)
        ax.scatter(*p[-1, i], color=c, s=14)
    ax.scatter(*h.target, color="gold", edgecolor="k", s=80, marker="*", label="target")
    a = h.airspace
    ax.set_xlim(0, a.size_x)
    ax.set_ylim(0, a.size_y)
    ax.set_zlim(0, max(a.z_max, float(h.city.box_max[:, 2].max(initial=0.0))))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=35, azim=-60)


def _draw_top(ax: Any, h: EpisodeHistory, upto: int) -> None:
    from matplotlib.patches import Circle, Rectangle

    ceiling = h.airspace.z_max
    for lo, hi in zip(h.city.box_min, h.city.box_max):
        tall = hi[2] > ceiling
        ax.add_patch(
            Rectangle(lo[:2], *(hi[:2] - lo[:2]), facecolor="0.35" if tall else "0.75", edgecolor="0.2", lw=0.5)
        )
    ax.add_patch(Circle((float(h.target[0]), float(h.target[1])), h.target_radius, color="gold", alpha=0.6))
    p = np.stack(h.positions[: upto + 1])
    for i in range(p.shape[1]):
        c = _COLORS[i % len(_COLORS)]
        ax.plot(p[:, i, 0], p[:, i, 1], color=c, lw=1.2)
        ax.plot(*p[0, i, :2], "o", color=c, ms=3)
    ax.set_xlim(0, h.airspace.size_x)
    ax.set_ylim(0, h.airspace.size_y)
    ax.set_aspect("equal")
    ax.set_title("top view (dark: above the ceiling)", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _draw_distances(ax: Any, h: EpisodeHistory, upto: int, total: int) -> None:
    d = h.follower_leader_distances()[: upto + 1]
    t = np.arange(d.shape[0]) * h.dt
    for j in range(d.shape[1]):
        ax.plot(t, d[:, j], color=_COLORS[(j + 1) % len(_COLORS)], lw=1.0, label=h.agents[j + 1])
    ax.axhline(h.formation_distance, color="k", ls="--", lw=0.8, label="d_form")
    ax.set_xlim(0, max(total, 1) * h.dt)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("follower-leader distance (m)")
    ax.legend(fontsize=7, loc="upper right")


def _trajectory_figure(h: EpisodeHistory, upto: int | None = None, dpi: int = 100) -> Figure:
    total = len(h.positions) - 1
    upto = total if upto is None else upto
    fig = _new_figure((13, 4.6), dpi)
    grid = fig.add_gridspec(1, 3, width_ratios=(1.25, 1.0, 1.0))
    _draw_3d(fig.add_subplot(grid[0], projection="3d"), h, upto)
    _draw_top(fig.add_subplot(grid[1]), h, upto)
    _draw_distances(fig.add_subplot(grid[2]), h, upto, total)
    end = f", {h.end_cause}" if h.end_cause and upto == total else ""
    fig.suptitle(f"urban inspection: step {upto}{end}")
    fig.tight_layout()
    return fig


def _to_rgb(fig: Figure) -> np.ndarray:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def render_frame(source: Any, width: float = 6.4, height: float = 4.8, dpi: int = 80) -> np.ndarray:
    """A 3-D frame of the episode so far (buildings, UAVs, target, trails) as HxWx3 uint8.

    :param source: an env or its :class:`~urban_uav.history.EpisodeHistory`.
    :param width: figure width in inches.
    :param height: figure height in inches.
    :param dpi: resolution.
    """
    h = _history(source)
    fig = _new_figure((width, height), dpi)
    ax = fig.add_subplot(projection="3d")
    _draw_3d(ax, h, len(h.positions) - 1)
    ax.legend(fontsize=6, loc="upper left")
    return _to_rgb(fig)


def show_frame(source: Any, fig: Any = None) -> Any:
    """Draw the current frame in a window (``render_mode="human"``); reuses ``fig`` when given.

    :param source: an env or its history.
    :param fig: the pyplot figure of a previous call.
    :return: the figure, to pass back next time.
    """
    import matplotlib.pyplot as plt

    frame = render_frame(source)
    if fig is None:
        fig = plt.figure()
        fig.add_subplot().set_axis_off()
    ax = fig.axes[0]
    ax.clear()
    ax.set_axis_off()
    ax.imshow(frame)
    plt.pause(0.001)
    return fig


def close_figure(fig: Any) -> None:
    """Close a figure opened by :func:`show_frame`.

    :param fig: the figure.
    """
    import matplotlib.pyplot as plt

    plt.close(fig)


def save_trajectory_png(source: Any, path: str | Path, dpi: int = 100) -> Path:
    """Write the episode's trajectory: 3-D view, top view with buildings, follower-leader distances.

    :param source: an env (its last episode) or an :class:`~urban_uav.history.EpisodeHistory`.
    :param path: output file.
    :param dpi: resolution.
    :return: the path written.
    """
    path = Path(path)
    _trajectory_figure(_history(source), dpi=dpi).savefig(path)
    return path


def save_trajectory_gif(source: Any, path: str | Path, frames: int = 40, fps: int = 8, dpi: int = 60) -> Path:
    """Animate the episode's trajectory (the PNG's three panels, growing) as a GIF.

    :param source: an env or an :class:`~urban_uav.history.EpisodeHistory`.
    :param path: output file.
    :param frames: number of frames, evenly spread over the episode.
    :param fps: frames per second.
    :param dpi: resolution.
    :return: the path written.
    """
    from matplotlib.animation import PillowWriter

    h = _history(source)
    path = Path(path)
    total = len(h.positions) - 1
    steps = np.unique(np.linspace(0, total, max(frames, 1)).round().astype(int))
    fig = _trajectory_figure(h, upto=0, dpi=dpi)
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(path), dpi=dpi):
        for upto in steps:
            fig.clear()
            new = _trajectory_figure(h, upto=int(upto), dpi=dpi)
            # Re-draw onto the writer's figure: copy the new figure's pixels in as an image.
            ax = fig.add_axes((0, 0, 1, 1))
            ax.set_axis_off()
            ax.imshow(_to_rgb(new))
            writer.grab_frame()
    return path
