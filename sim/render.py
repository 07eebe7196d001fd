"""Pictures of the world in the style of the paper's Fig 16: obstacles, the plume's concentration
on a log colour scale, a wind arrow, robots as oriented discs (red while detecting) and the links
between neighbours. Matplotlib with the Agg backend; snapshots are PNG, animations GIF.
"""

from __future__ import annotations

import math

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import PillowWriter  # noqa: E402
from matplotlib.collections import LineCollection, PatchCollection  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402

#: the concentration image spans this many decades below its maximum
PLUME_DECADES = 4.0
PLUME_CELLS = 200  # along the longer arena side


def _plume_grid(world, cells: int = PLUME_CELLS):
    w, h = world.arena.width, world.arena.height
    step = max(w, h) / cells
    xs = np.arange(step / 2, w, step)
    ys = np.arange(step / 2, h, step)
    return xs, ys, world.plume.grid(xs, ys)


def _draw_plume(ax, world, grid=None):
    if grid is None:
        xs, ys, c = _plume_grid(world)
    else:
        xs, ys, c = grid
    top = float(np.max(c)) if np.size(c) else 0.0
    if not top > 0:
        return None
    lo = top * 10.0 ** -PLUME_DECADES
    masked = np.ma.masked_less(c, lo)
    return ax.imshow(masked, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), cmap="viridis",
                     norm=LogNorm(vmin=lo, vmax=top), interpolation="bilinear", zorder=0, alpha=0.9)


def _draw_obstacles(ax, world):
    arena = world.arena
    ax.add_patch(plt.Rectangle((0, 0), arena.width, arena.height, fill=False, lw=2, ec="k", zorder=3))
    if arena.polygons:
        ax.add_collection(PatchCollection([Polygon(p, closed=True) for p in arena.polygons],
                                          fc="0.35", ec="k", zorder=3))
    if arena.grid is not None:
        g = arena.grid
        rows, cols = g.occupied.shape
        extent = (g.origin[0], g.origin[0] + cols * g.resolution, g.origin[1], g.origin[1] + rows * g.resolution)
        ax.imshow(np.ma.masked_equal(g.occupied.astype(float), 0.0), origin="lower", extent=extent,
                  cmap="Greys", vmin=0, vmax=1.2, interpolation="nearest", zorder=2)


def _draw_wind(ax, world):
    w, h = world.arena.width, world.arena.height
    vec = world.wind.vector
    speed = float(np.hypot(*vec))
    if speed <= 0:
        return
    length = 0.12 * max(w, h)
    d = vec / speed * length
    x0, y0 = 0.06 * w, 0.92 * h
    ax.annotate("", xy=(x0 + d[0], y0 + d[1]), xytext=(x0, y0),
                arrowprops=dict(arrowstyle="-|>", lw=2, color="tab:blue"), zorder=6)
    ax.text(x0, y0 - 0.05 * h, f"wind {speed:.2g} m/s", color="tab:blue", fontsize=8, zorder=6)


def _draw_robots(ax, poses: np.ndarray, radius: float, detecting=None, links=None):
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    if links:
        segs = [(poses[i, :2], poses[j, :2]) for i, j in links]
        ax.add_collection(LineCollection(segs, colors="tab:orange", lw=1.2, zorder=4))
    det = np.zeros(len(poses), bool) if detecting is None else np.asarray(detecting, bool)
    discs = [Circle((x, y), radius) for x, y, _ in poses]
    colours = np.where(det, "red", "white")
    ax.add_collection(PatchCollection(discs, fc=colours, ec="k", lw=0.8, zorder=5))
    heads = [((x, y), (x + radius * np.cos(t), y + radius * np.sin(t))) for x, y, t in poses]
    ax.add_collection(LineCollection(heads, colors="k", lw=1.0, zorder=6))


def _link_indices(world, links):
    """Links as index pairs into world.robot_ids; ids are accepted too."""
    if not links:
        return []
    index = {rid: k for k, rid in enumerate(world.robot_ids)}
    return [(index.get(i, i), index.get(j, j)) for i, j in links]


def draw_snapshot(ax, world, links=None, show_plume: bool = True, title: str | None = None):
    """Draw the world now on `ax`. links: pairs of robot indices (into world.robot_ids) or ids."""
    if show_plume:
        _draw_plume(ax, world)
    _draw_obstacles(ax, world)
    _draw_wind(ax, world)
    ids = world.robot_ids
    poses = np.array([world.poses()[r] for r in ids]).reshape(-1, 3)
    flags = world.detections()
    detecting = [flags[r] for r in ids]
    _draw_robots(ax, poses, world.radius, detecting, _link_indices(world, links))
    sx, sy = world.plume.source_xy
    ax.plot([sx], [sy], marker="*", ms=12, color="gold", mec="k", zorder=7)
    ax.set_xlim(0, world.arena.width)
    ax.set_ylim(0, world.arena.height)
    ax.set_aspect("equal")
    xlabel, ylabel = axis_labels(float(world.cfg.wind.direction_rad))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title if title is not None else f"t = {world.t:.1f} s")
    return ax


def axis_labels(wind_direction_rad: float) -> tuple[str, str]:
    """World-axis labels that say which axis is downwind when the wind runs along one of them."""
    d = math.remainder(wind_direction_rad, 2 * math.pi)
    if abs(d) < 1e-9:
        return "x (m), downwind", "y (m), cross-wind"
    if abs(abs(d) - math.pi) < 1e-9:
        return "x (m), upwind", "y (m), cross-wind"
    if abs(d - math.pi / 2) < 1e-9:
        return "x (m), cross-wind", "y (m), downwind"
    if abs(d + math.pi / 2) < 1e-9:
        return "x (m), cross-wind", "y (m), upwind"
    return "x (m)", f"y (m); wind towards {math.degrees(d):.0f} deg from +x"


def _figure(world):
    aspect = world.arena.height / world.arena.width
    w_in = 7.0 if aspect <= 1 else max(3.5, 7.0 / aspect) + 1.0
    h_in = max(3.0, 7.0 * aspect) if aspect <= 1 else 7.0
    return plt.subplots(figsize=(w_in, h_in), dpi=100)


def save_snapshot(path: str | Path, world, links=None, show_plume: bool = True) -> Path:
    """Write a PNG of the world now."""
    fig, ax = _figure(world)
    draw_snapshot(ax, world, links, show_plume)
    image = next((im for im in ax.images if isinstance(im.norm, LogNorm)), None)
    if image is not None:
        fig.colorbar(image, ax=ax, shrink=0.7, label="concentration (g/m$^3$)")
    fig.tight_layout()
    p = Path(path)
    fig.savefig(p, format="png")
    plt.close(fig)
    return p


def save_animation(path: str | Path, frames: list[dict], world, fps: int = 10,
                   show_plume: bool = True) -> Path:
    """Write a GIF from recorded frames.

    Each frame is a dict with t (s) and poses (N, 3), and optionally links (index pairs),
    detecting (N,) bools and plume (xs, ys, grid) to draw that frame's own concentration field;
    without it the world's current plume is the background of every frame.
    """
    if not frames:
        raise ValueError("save_animation needs at least one frame")
    fig, ax = _figure(world)
    background = _plume_grid(world) if show_plume else None
    writer = PillowWriter(fps=fps)
    p = Path(path)
    with writer.saving(fig, str(p), dpi=80):
        for frame in frames:
            ax.clear()
            if show_plume:
                _draw_plume(ax, world, frame.get("plume", background))
            _draw_obstacles(ax, world)
            _draw_wind(ax, world)
            _draw_robots(ax, frame["poses"], world.radius, frame.get("detecting"), frame.get("links"))
            sx, sy = world.plume.source_xy
            ax.plot([sx], [sy], marker="*", ms=12, color="gold", mec="k", zorder=7)
            ax.set_xlim(0, world.arena.width)
            ax.set_ylim(0, world.arena.height)
            ax.set_aspect("equal")
            ax.set_title(f"t = {float(frame['t']):.1f} s")
            writer.grab_frame()
    plt.close(fig)
    return p
