"""Detection probability of stationary gas sensors: eq 2 (one sensor) and eq 3 (N sensors).

Eq 2 is applied exactly as written: P = k*Q / (2*pi*U*sigma_y(x)*sigma_z(x)) *
exp(-(y - y0)^2 / (2*sigma_y(x)^2)), with x the downwind distance from the source to the
sensor, Q in g/s, U in m/s and k the sensor sensitivity in m^3/g (k*Q/U is then a
concentration times k, dimensionless). The result is clipped to [0, 1] and is zero for a
source that is not upwind of the sensor (x <= 0).
"""

from __future__ import annotations

import math

import numpy as np

from swarmd.science.dispersion import sigma_y_m, sigma_z_m


def log_detection_probability(downwind_m, crosswind_m, wind_mps, stability: str, k: float, q_gps: float):
    """Natural log of eq 2 before clipping; -inf where the source is not upwind (x <= 0).

    Working in logs avoids inf*0 at tiny x, where the peak overflows and the Gaussian underflows.
    `wind_mps` is one speed or an array that broadcasts with the positions (one per trial).
    """
    x = np.asarray(downwind_m, dtype=float)
    y = np.asarray(crosswind_m, dtype=float)
    upwind = x > 0
    xs = np.where(upwind, x, 1.0)
    sy = sigma_y_m(xs, stability)
    sz = sigma_z_m(xs, stability)
    with np.errstate(divide="ignore"):
        lead = np.log(k * q_gps / (2.0 * math.pi * np.asarray(wind_mps, dtype=float)))
        logp = lead - np.log(sy) - np.log(sz) - y**2 / (2.0 * sy**2)
    return np.where(upwind, logp, -np.inf)


def detection_probability(downwind_m, crosswind_m, wind_mps, stability: str, k: float, q_gps: float):
    """Eq 2, clipped to [0, 1]: probability that a sensor detects odour patches from a source
    at downwind distance `downwind_m` (source -> sensor, m) and cross-wind offset `crosswind_m` (m)."""
    logp = log_detection_probability(downwind_m, crosswind_m, wind_mps, stability, k, q_gps)
    p = np.exp(np.minimum(logp, 0.0))
    return p if p.ndim else float(p)


def combined_probability(probabilities, axis: int = 0):
    """Eq 3: probability that at least one of N independent sensors detects: 1 - prod(1 - P_i)."""
    p = np.asarray(probabilities, dtype=float)
    return 1.0 - np.prod(1.0 - p, axis=axis)
