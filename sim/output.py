"""What a `swarm sim` run leaves in its output directory.

    trajectory.csv   one row per tick and robot: tick,t_s,robot,x_m,y_m,theta_rad,v_cmd_mps,
                     omega_cmd_rps,gas,detection (what the robot observed and was commanded)
    events.jsonl     every agent event received over Zenoh (arrival order)
    summary.json     the stable contract (fields in docs/protocol.md#summary)
    snapshot_*.png   pictures like the paper's Fig 16; run.gif the animation
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from swarmd.trajectory import TRAJECTORY_HEADER


def write_trajectory(path: Path, rows) -> None:
    """Rows from SimSwarm.run_trial, written with repr() floats: bit-identical runs give equal files."""
    with open(path, "w") as f:
        f.write(TRAJECTORY_HEADER + "\n")
        for tick, t, robot, x, y, th, v, w, gas, det in rows:
            f.write(f"{tick},{t!r},{robot},{x!r},{y!r},{th!r},{v!r},{w!r},{gas!r},{det}\n")


def write_events(path: Path, events) -> None:
    with open(path, "w") as f:
        for e in events:
            f.write(json.dumps(e, sort_keys=True) + "\n")


def summary_of(outcome: dict, seed: int) -> dict:
    """The summary.json contract (keep these fields; add, never rename)."""
    return {
        "robots": outcome["robots"],
        "robot_ids": outcome["robot_ids"],
        "seed": seed,
        "formation": outcome["formation"],
        "wind": outcome["wind"],
        "d1_m": outcome["d1_m"],
        "engine": outcome.get("engine", "processes"),
        "formation_error": outcome["formation_metric"]["error"] if outcome.get("formation_metric") else None,
        "formation_metrics": outcome.get("formation_metric"),
        "formation_metric_label": outcome.get("formation_metric_label"),
        "line_metrics": outcome["formation_error"],
        "formation_error_series": [[t, e] for t, e in outcome["formation_error_series"]],
        "time_to_formation_s": outcome["time_to_formation_s"],
        "first_detection": outcome["first_detection"],
        "collisions": outcome["collisions"],
        "collisions_detail": outcome["collisions_detail"],
        "dropped_messages": outcome["dropped_messages"],
        "late_ticks": outcome["late_ticks"],
        "lost_robots": outcome["lost_robots"],
        "faults": outcome["faults"],
        "final_poses": outcome["final_poses"],
        "delivery": outcome.get("delivery"),
        "sim_seconds": outcome["sim_seconds"],
        "ticks": outcome["ticks"],
        "wall_seconds": round(outcome["wall_seconds"], 3),
    }


def links_of(positions, delta_d: float) -> list[tuple[int, int]]:
    """Pairs of robots within Delta_d of each other (the neighbour links drawn in Fig 16)."""
    from sim.spatial import close_pairs

    pos = np.asarray(positions, dtype=float).reshape(-1, np.shape(positions)[-1] if len(positions) else 2)[:, :2]
    i, j = close_pairs(pos, None, delta_d)
    return list(zip(i.tolist(), j.tolist()))


def plot_formation_error(path: Path, series, t_formation,
                         label: str = "formation error (spread/D1 + gap error)") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.2))
    floor = 1e-4  # an exact line reads 0; draw it at the floor of the log axis
    if series:
        t, e = zip(*series)
        ax.plot(t, np.maximum(np.asarray(e, dtype=float), floor), lw=1.5)
    if t_formation is not None:
        ax.axvline(t_formation, color="g", ls="--", label=f"established at {t_formation:.1f} s")
        ax.legend()
    ax.set_xlabel("time (s)")
    ax.set_ylabel(label)
    ax.set_yscale("log")
    ax.set_ylim(bottom=floor)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def save_swarm_snapshot(path: Path, world, links, margin_m: float = 1.5) -> None:
    """Fig 16-style picture: the whole arena, and beside it a close-up of the swarm (robots,
    detections, neighbour links within Delta_d, the plume around them)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    from sim.render import draw_snapshot

    fig, (whole, near) = plt.subplots(1, 2, figsize=(12, 5.5), dpi=100)
    draw_snapshot(whole, world, links)
    draw_snapshot(near, world, links, title="the swarm (close-up)")
    poses = world.poses()
    if poses:
        xy = np.array([p[:2] for p in poses.values()])
        lo, hi = xy.min(axis=0) - margin_m, xy.max(axis=0) + margin_m
        half = 0.5 * max(hi - lo)
        c = 0.5 * (lo + hi)
        near.set_xlim(c[0] - half, c[0] + half)
        near.set_ylim(c[1] - half, c[1] + half)
        whole.add_patch(matplotlib.patches.Rectangle((c[0] - half, c[1] - half), 2 * half, 2 * half,
                                                     fill=False, ec="k", lw=0.8, ls="--"))
    image = next((im for im in whole.images if isinstance(im.norm, LogNorm)), None)
    if image is not None:
        fig.colorbar(image, ax=[whole, near], shrink=0.7, label="concentration (g/m$^3$)")
    fig.savefig(path, format="png")
    plt.close(fig)
