"""From force to a differential-drive command: eqs 18-21.

* eq 18: F_s = F_cr + F_obs + F_G (summed by the caller);
* eq 19: theta_d = atan2(F_y, F_x);
* eq 20: omega = -k * wrap(theta - theta_d), wrap(a) = mod(a + pi, 2 pi) - pi, clipped to
  +-omega_max. The paper's lambda = 0.1 is a gain per simulation step; here k = lam / T with
  T = control_period_s (0.1 s, i.e. 10 Hz), so the default k is 1 /s whatever the actual dt;
* eq 21: v(t) = v(t - dt) + eta F_s dt, the velocity as a 2-D vector, with two additions:
  the memory decays as exp(-damping dt) (without it the spring forces of eqs 12-13 make an
  undamped oscillator and the line never settles) and its norm is capped at v_max.

A differential-drive robot cannot move sideways, so the forward speed is the projection of the
eq 21 velocity on the current heading, clipped to [0, v_max] (or [-v_max, v_max] when reversing
is allowed). The memory kept for the next step is the velocity the robot was commanded to have,
v_fwd * (cos theta, sin theta): the part of eq 21's vector the body could not follow is dropped.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(a):
    """Angle(s) wrapped into [-pi, pi), as in eq 20."""
    return np.mod(np.asarray(a, dtype=float) + np.pi, 2.0 * np.pi) - np.pi


def desired_heading(force) -> np.ndarray:
    """Eq 19: the direction of the total force (..., 2) -> (...)."""
    force = np.asarray(force, dtype=float)
    return np.arctan2(force[..., 1], force[..., 0])


def heading_rate(theta, theta_d, gain_per_s: float, omega_max: float) -> np.ndarray:
    """Eq 20: P-control of the heading with wrap-around, clipped to +-omega_max (rad/s)."""
    err = wrap_angle(np.asarray(theta, dtype=float) - np.asarray(theta_d, dtype=float))
    return np.clip(-gain_per_s * err, -omega_max, omega_max)


def velocity_update(v_prev, force, dt, eta: float, damping_per_s: float, v_max: float):
    """Eq 21 with a decaying memory: exp(-damping dt) v_prev + eta F dt, norm capped at v_max.

    `dt` is one number or one per robot (the leading shape of `force`)."""
    dt = np.asarray(dt, dtype=float)
    dt = dt[..., None] if dt.ndim else dt
    v = np.exp(-damping_per_s * dt) * np.asarray(v_prev, dtype=float) + eta * np.asarray(force) * dt
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    scale = np.where(speed > v_max, v_max / np.where(speed > 0, speed, 1.0), 1.0)
    return v * scale


def forward_speed(v_vec, theta, v_max: float, allow_reverse: bool = False) -> np.ndarray:
    """The eq 21 velocity projected on the heading, clipped to [0 or -v_max, v_max]."""
    v_vec = np.asarray(v_vec, dtype=float)
    theta = np.asarray(theta, dtype=float)
    along = v_vec[..., 0] * np.cos(theta) + v_vec[..., 1] * np.sin(theta)
    return np.clip(along, -v_max if allow_reverse else 0.0, v_max)


def motion_step(v_prev, force, theta, dt, params):
    """One control step for robot(s) at heading `theta` (...) under total force (..., 2).

    Returns (v_fwd, omega, theta_d, v_des, v_memory): the command, the eq 19 heading, the eq 21
    velocity vector, and the memory to pass back as `v_prev` next step.
    """
    force = np.asarray(force, dtype=float)
    theta = np.asarray(theta, dtype=float)
    v_des = velocity_update(v_prev, force, dt, params.eta, params.damping_per_s, params.v_max_mps)
    theta_d = desired_heading(force)
    has_force = np.linalg.norm(force, axis=-1) > params.force_deadband
    # No force (no neighbours, no obstacles): no heading demand, so the robot keeps its heading.
    theta_d = np.where(has_force, theta_d, theta)
    omega = heading_rate(theta, theta_d, params.lam_per_s, params.omega_max_rps)
    v_fwd = forward_speed(v_des, theta, params.v_max_mps, params.allow_reverse)
    v_memory = v_fwd[..., None] * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    return v_fwd, omega, theta_d, v_des, v_memory
