"""Cross-wind line-up forces, paper section 3.1 (eqs 10-15).

Inputs are the offsets p_ij = p_i - p_j (world frame, shape (..., K, 2)) from robot i to each of
its K neighbours j, and robot i's measured wind direction (..., 2). In the wind frame (eq 10)
X_ij = x_i - x_j and Y_ij = y_i - y_j. As printed, with these definitions:

* eq 13, Fx = -mu3 X_ij / |p_ij|^2, pulls i toward j's X (attraction) while |X_ij| < D2;
* eq 12, Fy = -mu (|Y_ij| - D1) / |p_ij|^2 * sign(Y_ij): for |Y_ij| < D1 the bracket is negative,
  so Fy points along +Y_ij, away from j (repulsion, mu1); for D1 < |Y_ij| < D2 it points toward
  j (attraction, mu2); beyond D2 it is zero.

So the printed formulas already do what the text says; only the "-F_cr^ij is the force applied
to robot i" in the paper's list of symbols has a spurious minus (a sign flip there would make the
robots clump): the force on i is +F_cr^ij as written in eqs 12-13.

Edge cases the paper leaves open (see docs/control.md):
* 1/|p_ij|^2 uses max(|p_ij|, softening * D1)^2, so forces stay bounded when robots coincide.
* Y_ij == 0 exactly (eq 12 is undefined there) repels along sign(X_ij), which is antisymmetric
  (robot j pushes the other way), and along +Y when the robots coincide exactly.
"""

from __future__ import annotations

import numpy as np

from swarmd.control.frames import from_wind_frame, to_wind_frame


def _side(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """sign(Y), falling back to sign(X) and then +1 where it is zero."""
    s = np.sign(y)
    s = np.where(s == 0, np.sign(x), s)
    return np.where(s == 0, 1.0, s)


def inverse_square(dist2: np.ndarray, d1: np.ndarray, softening: float) -> np.ndarray:
    """1 / max(|p|^2, (softening * D1)^2): the eq 12-13 distance weight, bounded near zero."""
    floor = (softening * d1) ** 2
    return 1.0 / np.maximum(dist2, floor)


def lineup_pair_forces(
    p_ij: np.ndarray,
    wind_dir: np.ndarray,
    d1,
    d2,
    mu1: float,
    mu2: float,
    mu3: float,
    softening: float = 0.1,
    mask: np.ndarray | None = None,
    x_reach=None,
) -> np.ndarray:
    """Force of each neighbour j on robot i (eqs 11-13), world frame, shape (..., K, 2).

    `wind_dir` (..., 2) must be a unit vector (robot i's X axis, eq 10); `d1`, `d2` broadcast to
    the leading shape (...). `mask` (..., K) False drops a neighbour (e.g. beyond Delta_d).
    `x_reach` (default D2, as printed) is where eq 13's X attraction ends.
    """
    p_ij = np.asarray(p_ij, dtype=float)
    u = np.asarray(wind_dir, dtype=float)
    d1 = np.asarray(d1, dtype=float)[..., None]
    d2 = np.asarray(d2, dtype=float)[..., None]
    xr = d2 if x_reach is None else np.asarray(x_reach, dtype=float)[..., None]
    x, y = to_wind_frame(p_ij, u)  # X_ij, Y_ij
    w = inverse_square(x * x + y * y, d1, softening)
    ay = np.abs(y)
    # eq 12: repulsion (mu1) inside D1, attraction (mu2) between D1 and D2, zero beyond.
    gain = np.where(ay < d1, mu1, np.where(ay < d2, mu2, 0.0))
    fy = -gain * (ay - d1) * w * _side(y, x)
    # eq 13: attraction of X_ij while |X_ij| < D2.
    fx = np.where(np.abs(x) < xr, -mu3 * x * w, 0.0)
    if mask is not None:
        keep = np.asarray(mask, dtype=bool)
        fx = np.where(keep, fx, 0.0)
        fy = np.where(keep, fy, 0.0)
    return from_wind_frame(fx, fy, u[..., None, :])


def lineup_force(p_ij, wind_dir, d1, d2, mu1, mu2, mu3, softening=0.1, mask=None, x_reach=None) -> np.ndarray:
    """Total cross-wind line-up force on robot i, eq 15: the sum over neighbours. Shape (..., 2)."""
    return lineup_pair_forces(p_ij, wind_dir, d1, d2, mu1, mu2, mu3, softening, mask, x_reach).sum(axis=-2)


def neighbour_mask(p_ij: np.ndarray, delta_d) -> np.ndarray:
    """Neighbours that count: finite offsets with |p_ij| <= Delta_d (the detection range)."""
    p_ij = np.asarray(p_ij, dtype=float)
    dist = np.linalg.norm(p_ij, axis=-1)
    return np.isfinite(dist) & (dist <= np.asarray(delta_d, dtype=float)[..., None])
