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
    shape = np.broadcast_shapes(r.shape[:-1], theta.shape)
    r = np.broadcast_to(r, shape + r.shape[-1:]).reshape(-1, r.shape[-1])
    a = np.broadcast_to(a, r.shape) if a.ndim == 1 else np.broadcast_to(a, shape + a.shape[-1:]).reshape(r.shape)
    th = np.broadcast_to(theta, shape).reshape(-1)
    clearance = r - robot_radius
    valid = np.isfinite(r) & (r > 0) & np.isfinite(a) & (clearance <= (np.inf if influence is None else influence))
    # Only the beams that feel something are computed (most beams of most robots see nothing
    # near); each robot's sum runs over its beams in beam order (np.bincount), the same
    # arithmetic whether one robot or thousands are computed at once.
    rows, cols = np.nonzero(valid)
    mag = c1 / np.maximum(clearance[rows, cols], min_clearance) ** n
    world = a[rows, cols] + th[rows]
    # The hit point lies along the beam; the vector toward the centre points back along it.
    fx = -np.bincount(rows, weights=mag * np.cos(world), minlength=len(r))
    fy = -np.bincount(rows, weights=mag * np.sin(world), minlength=len(r))
    return np.stack([fx, fy], axis=-1).reshape(shape + (2,))
