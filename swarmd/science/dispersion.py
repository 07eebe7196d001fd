"""Gaussian plume dispersion: Briggs (1973) urban sigmas (paper Table 1) and eq 1.

Coordinates are relative to the source: x downwind (m, along the mean wind), y cross-wind (m),
z vertical (m). The sigmas are in metres for x in metres.
"""

from __future__ import annotations

import math

import numpy as np

from swarmd.errors import ConfigError

#: The four environmental-condition groups of Table 1, in the paper's order.
STABILITY_CLASSES = ("A-B", "C", "D", "E-F")

# Table 1 as (coefficient, curvature, exponent) per sigma: sigma(x) = c * x * (1 + b*x)**e.
_TABLE_1 = {
    "A-B": ((0.32, 0.0004, -0.5), (0.24, 0.001, 0.5)),
    "C": ((0.22, 0.0004, -0.5), (0.20, 0.0, 0.0)),
    "D": ((0.16, 0.0004, -0.5), (0.14, 0.0003, -0.5)),
    "E-F": ((0.11, 0.0004, -0.5), (0.08, 0.0015, -0.5)),
}

_ALIASES = {"AB": "A-B", "A": "A-B", "B": "A-B", "B-A": "A-B", "EF": "E-F", "F-E": "E-F",
            "E": "E-F", "F": "E-F"}


def parse_stability(value) -> str:
    """Canonical class name ('A-B', 'C', 'D', 'E-F') for a user-given name (case-insensitive)."""
    if isinstance(value, str):
        key = value.strip().upper()
        key = _ALIASES.get(key, key)
        if key in _TABLE_1:
            return key
    raise ConfigError("stability", value, f"unknown stability class, expected one of {', '.join(STABILITY_CLASSES)}")


def _sigma(x_m, coeffs):
    c, b, e = coeffs
    x = np.asarray(x_m, dtype=float)
    return c * x * (1.0 + b * x) ** e


def sigma_y_m(x_m, stability: str):
    """Horizontal (cross-wind) spread sigma_y(x) in m at downwind distance x (m), Table 1."""
    return _sigma(x_m, _TABLE_1[parse_stability(stability)][0])


def sigma_z_m(x_m, stability: str):
    """Vertical spread sigma_z(x) in m at downwind distance x (m), Table 1."""
    return _sigma(x_m, _TABLE_1[parse_stability(stability)][1])


def small_x_slopes(stability: str) -> tuple[float, float]:
    """(d sigma_y/dx, d sigma_z/dx) at x -> 0: the plume's opening rates in the near field."""
    sy, sz = _TABLE_1[parse_stability(stability)]
    return sy[0], sz[0]


def mean_concentration_gpm3(x_m, y_m, z_m, q_gps: float, wind_mps: float, stability: str):
    """Mean concentration (g/m^3) at (x, y, z) from a source at the origin, eq 1.

    Zero where x <= 0 (not downwind of the source). q_gps is the release rate in g/s and
    wind_mps the mean wind speed in m/s.
    """
    if not (math.isfinite(wind_mps) and wind_mps > 0):
        raise ConfigError("wind_mps", wind_mps, "must be a finite number > 0")
    x = np.asarray(x_m, dtype=float)
    y = np.asarray(y_m, dtype=float)
    z = np.asarray(z_m, dtype=float)
    downwind = x > 0
    xs = np.where(downwind, x, 1.0)
    sy = sigma_y_m(xs, stability)
    sz = sigma_z_m(xs, stability)
    c = q_gps / (2.0 * math.pi * wind_mps * sy * sz) * np.exp(-(y**2) / (2 * sy**2) - (z**2) / (2 * sz**2))
    out = np.where(downwind, c, 0.0)
    return out if out.ndim else float(out)
