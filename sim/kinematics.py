"""Unicycle (differential-drive) kinematics with speed and acceleration limits, vectorised.

A command (v, omega) is first clipped to |v| <= v_max, |omega| <= omega_max; the actual speeds
then move towards it by at most a_max*dt and alpha_max*dt per step; the pose is integrated
exactly along the circular arc the constant (v, omega) traces during dt.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(theta):
    """Wrap to [-pi, pi)."""
    return (np.asarray(theta) + np.pi) % (2 * np.pi) - np.pi


def limit_speeds(v, omega, v_cmd, omega_cmd, dt, v_max, omega_max, a_max, alpha_max):
    """New actual (v, omega) arrays after saturation and acceleration limits."""
    v_cmd = np.clip(v_cmd, -v_max, v_max)
    omega_cmd = np.clip(omega_cmd, -omega_max, omega_max)
    v_new = v + np.clip(v_cmd - v, -a_max * dt, a_max * dt)
    omega_new = omega + np.clip(omega_cmd - omega, -alpha_max * dt, alpha_max * dt)
    return v_new, omega_new


def integrate(poses: np.ndarray, v, omega, dt: float) -> np.ndarray:
    """(..., 3) poses after driving each robot at constant (v, omega) (...) for dt (exact arc)."""
    poses = np.atleast_2d(poses)
    x, y, th = poses[..., 0], poses[..., 1], poses[..., 2]
    v = np.asarray(v, dtype=float)
    omega = np.asarray(omega, dtype=float)
    dth = omega * dt
    straight = np.abs(dth) < 1e-9
    safe_w = np.where(straight, 1.0, omega)
    th1 = th + dth
    # arc: x += v/w (sin th1 - sin th), y -= v/w (cos th1 - cos th); straight-line limit otherwise
    dx = np.where(straight, v * dt * np.cos(th + 0.5 * dth), v / safe_w * (np.sin(th1) - np.sin(th)))
    dy = np.where(straight, v * dt * np.sin(th + 0.5 * dth), -v / safe_w * (np.cos(th1) - np.cos(th)))
    return np.stack([x + dx, y + dy, wrap_angle(th1)], axis=-1)
