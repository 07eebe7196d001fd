"""The robot's wind frame (eq 10): X along the measured air flow U, Y 90 degrees to its left.

All helpers broadcast over leading axes, so one robot and a whole swarm share the same code.
"""

from __future__ import annotations

import numpy as np


def unit_wind(wind: np.ndarray, fallback: np.ndarray | None = None, calm: float = 0.0) -> np.ndarray:
    """Unit vectors along `wind` (..., 2). Where |wind| <= calm, use `fallback` (default world +x)."""
    wind = np.asarray(wind, dtype=float)
    speed = np.linalg.norm(wind, axis=-1, keepdims=True)
    if fallback is None:
        fallback = np.array([1.0, 0.0])
    fallback = np.broadcast_to(np.asarray(fallback, dtype=float), wind.shape)
    ok = np.isfinite(speed) & (speed > calm) & (speed > 0)
    safe = np.where(ok, speed, 1.0)
    return np.where(ok, wind / safe, fallback)


def cross_axis(u: np.ndarray) -> np.ndarray:
    """The wind frame's Y axis: `u` turned 90 degrees counter-clockwise."""
    u = np.asarray(u, dtype=float)
    return np.stack([-u[..., 1], u[..., 0]], axis=-1)


def to_wind_frame(vec: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) components of world vectors `vec` (..., K, 2) in the frame of unit wind `u` (..., 2)."""
    vec = np.asarray(vec, dtype=float)
    u = np.asarray(u, dtype=float)[..., None, :]
    x = vec[..., 0] * u[..., 0] + vec[..., 1] * u[..., 1]
    y = -vec[..., 0] * u[..., 1] + vec[..., 1] * u[..., 0]
    return x, y


def from_wind_frame(fx: np.ndarray, fy: np.ndarray, u: np.ndarray) -> np.ndarray:
    """World vectors (..., 2) from wind-frame components (...) and unit wind `u` (..., 2)."""
    u = np.asarray(u, dtype=float)
    fx = np.asarray(fx, dtype=float)
    fy = np.asarray(fy, dtype=float)
    return np.stack([fx * u[..., 0] - fy * u[..., 1], fx * u[..., 1] + fy * u[..., 0]], axis=-1)


def pairwise_offsets(positions: np.ndarray) -> np.ndarray:
    """p_ij = p_i - p_j for a swarm (N, 2) -> (N, N, 2); the diagonal is zero (mask it out)."""
    positions = np.asarray(positions, dtype=float)
    return positions[:, None, :] - positions[None, :, :]
