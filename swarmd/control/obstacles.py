"""Robot-to-environment forces, eq 16 (a reactive potential field after Khatib 1986).

Each beam j with a return contributes c1 / |d_j|^n along the unit vector from its hit point
toward the robot centre. The ranges come from a sensor at the robot centre, so the distance used
is the clearance d_j = range_j - robot_radius (floored at `min_clearance` so the force is
bounded). Beams with no return (inf, NaN, or a non-positive range) contribute nothing, and so do
beams whose clearance exceeds `influence` (None: no cut-off, as printed in eq 16).

Note that eq 16 is a plain sum: a dense scanner (the URG-04LX gives 682 beams) produces a force
hundreds of times that of the paper's five sensors, so c1 and `influence` are the knobs to tune.
"""

from __future__ import annotations

import numpy as np


def obstacle_force(
    ranges,
    angles,
    theta,
    c1: float = 1.0,
    n: int = 2,
    robot_radius: float = 0.0,
    influence: float | None = None,
    min_clearance: float = 0.01,
) -> np.ndarray:
    """World-frame obstacle force (..., 2) from ranges and robot-frame beam angles (..., M)."""
    r = np.asarray(ranges, dtype=float)
    a = np.asarray(angles, dtype=float)
    theta = np.asarray(theta, dtype=float)
    if r.shape[-1:] != a.shape[-1:]:
        raise ValueError(f"ranges {r.shape} and angles {a.shape} differ in beam count")
    if r.shape[-1] == 0:
        return np.zeros(np.broadcast_shapes(r.shape[:-1], theta.shape) + (2,))
    valid = np.isfinite(r) & (r > 0) & np.isfinite(a)
    clearance = np.where(valid, r - robot_radius, np.inf)
    if influence is not None:
        valid &= clearance <= influence
    clearance = np.maximum(np.where(valid, clearance, 1.0), min_clearance)
    mag = np.where(valid, c1 / clearance**n, 0.0)
    world = np.where(valid, a, 0.0) + theta[..., None]
    # The hit point lies along the beam; the vector toward the centre points back along it.
    fx = -(mag * np.cos(world)).sum(axis=-1)
    fy = -(mag * np.sin(world)).sum(axis=-1)
    return np.stack([fx, fy], axis=-1)
