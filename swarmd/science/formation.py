"""Formation geometry: cross-wind lines and the shape measures reported for a placement."""

from __future__ import annotations

import math

import numpy as np

from swarmd.errors import ConfigError


def _axes(wind_dir_rad: float) -> tuple[np.ndarray, np.ndarray]:
    u = np.array([math.cos(wind_dir_rad), math.sin(wind_dir_rad)])
    n = np.array([-u[1], u[0]])  # cross-wind, 90 deg CCW from the wind
    return u, n


def max_line_spacing_m(n_sensors: int, region_m, wind_dir_rad: float = 0.0) -> float:
    """Largest spacing (m) for which a cross-wind line of N sensors centred in the region fits in it."""
    if n_sensors < 2:
        return 0.0
    w, h = region_m
    _, n = _axes(wind_dir_rad)
    half = (n_sensors - 1) / 2.0
    limits = []
    for extent, comp in ((w / 2, abs(n[0])), (h / 2, abs(n[1]))):
        if comp > 1e-12:
            limits.append(extent / (half * comp))
    return min(limits) * (1 - 1e-9)


def crosswind_line(n_sensors: int, spacing_m: float, region_m, wind_dir_rad: float = 0.0) -> np.ndarray:
    """N positions (m) on a line perpendicular to the wind with equal spacing, pushed as far
    downwind as the region allows (its coverage lies upwind), centred cross-wind."""
    if n_sensors < 1:
        raise ConfigError("sensors", n_sensors, "must be >= 1")
    if not (math.isfinite(spacing_m) and spacing_m >= 0):
        raise ConfigError("spacing_m", spacing_m, "must be a finite number >= 0")
    w, h = region_m
    u, n = _axes(wind_dir_rad)
    offsets = (np.arange(n_sensors) - (n_sensors - 1) / 2.0)[:, None] * spacing_m * n[None, :]
    base = np.array([w / 2, h / 2]) + offsets
    # Largest t >= 0 with 0 <= base + t*u <= (w, h) for every sensor.
    t_max = math.inf
    for axis, size in ((0, w), (1, h)):
        if u[axis] > 1e-12:
            t_max = min(t_max, float(np.min((size - base[:, axis]) / u[axis])))
        elif u[axis] < -1e-12:
            t_max = min(t_max, float(np.min(-base[:, axis] / u[axis])))
    if not math.isfinite(t_max) or t_max < -1e-9:
        raise ConfigError("spacing_m", spacing_m, f"a line of {n_sensors} sensors does not fit in the region")
    pts = base + max(t_max, 0.0) * u[None, :]
    return np.clip(pts, [0.0, 0.0], [w, h])


def formation_stats(positions, wind_dir_rad: float = 0.0) -> dict:
    """Shape of a placement in the wind frame.

    downwind_spread_m   max - min of the downwind coordinates (0 for a perfect cross-wind line)
    spacing_mean_m/std  of the gaps between neighbours, sorted along the cross-wind axis
    """
    p = np.asarray(positions, dtype=float)
    u, n = _axes(wind_dir_rad)
    down = p @ u
    cross = np.sort(p @ n)
    gaps = np.diff(cross)
    return {
        "downwind_spread_m": float(down.max() - down.min()) if len(p) else 0.0,
        "spacing_mean_m": float(gaps.mean()) if gaps.size else 0.0,
        "spacing_std_m": float(gaps.std()) if gaps.size else 0.0,
    }
