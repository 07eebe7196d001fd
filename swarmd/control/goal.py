"""The swarm's goal force, eq 17: move up-wind once the line has settled.

F_G = -alpha * U when |F_cr| <= F_th (the robot and its neighbours sit on a cross-wind line),
zero otherwise. Off by default, as in the paper's evaluation runs (section 4.1.3).
"""

from __future__ import annotations

import numpy as np


def upwind_force(f_cr, wind, f_th: float, alpha: float, enabled: bool = True) -> np.ndarray:
    """Eq 17 for force(s) `f_cr` (..., 2) and measured air velocity `wind` (..., 2), world frame."""
    f_cr = np.asarray(f_cr, dtype=float)
    wind = np.asarray(wind, dtype=float)
    shape = np.broadcast_shapes(f_cr.shape, wind.shape)
    if not enabled:
        return np.zeros(shape)
    settled = np.linalg.norm(f_cr, axis=-1, keepdims=True) <= f_th
    return np.broadcast_to(np.where(settled, -alpha * wind, 0.0), shape).copy()
