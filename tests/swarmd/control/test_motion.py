"""Eqs 17-21: up-wind goal force, total force, desired heading, heading P-control, velocity update."""

import math

import numpy as np
import pytest

from swarmd.driver import Observation
from swarmd.control import (
    ControlParams,
    Controller,
    desired_heading,
    heading_rate,
    motion_step,
    upwind_force,
    velocity_update,
    wrap_angle,
)
from swarmd.control.motion import forward_speed
from swarmd.law import EQ9

TWO_PI = 2 * math.pi


# ---------------------------------------------------------------- eq 20: wrap and heading rate
def test_wrap_angle_range():
    np.testing.assert_allclose(wrap_angle([0.0, math.pi, -math.pi, 3 * math.pi, 6.2, -6.2]),
                               [0.0, -math.pi, -math.pi, -math.pi, 6.2 - TWO_PI, TWO_PI - 6.2], atol=1e-12)


def test_heading_wraps_and_turns_the_short_way():
    # theta = 3.1, theta_d = -3.1: the raw difference is 6.2 rad, but the short way is to keep
    # turning counter-clockwise through pi by 2 pi - 6.2 = 0.0832 rad. Eq 20 with lambda' = 1 /s:
    # omega = -1 * (mod(6.2 + pi, 2 pi) - pi) = 2 pi - 6.2 > 0.
    omega = heading_rate(3.1, -3.1, 1.0, 10.0)
    assert omega == pytest.approx(TWO_PI - 6.2)
    assert omega > 0
    # The mirror case turns clockwise by the same amount.
    assert heading_rate(-3.1, 3.1, 1.0, 10.0) == pytest.approx(-(TWO_PI - 6.2))


def test_heading_rate_p_gain_and_turn_limit():
    # error 0.5 rad, gain 1.0 /s -> omega = -0.5 (theta above theta_d: turn clockwise)
    assert heading_rate(0.5, 0.0, 1.0, 1.0) == pytest.approx(-0.5)
    # error pi/2 with gain 10 /s would ask 15.7 rad/s: clipped at omega_max = 1.0
    assert heading_rate(0.0, math.pi / 2, 10.0, 1.0) == pytest.approx(1.0)
    assert heading_rate(0.0, -math.pi / 2, 10.0, 1.0) == pytest.approx(-1.0)


def test_lambda_is_a_gain_per_control_period():
    p = ControlParams(lam=0.1, control_period_s=0.1)
    assert p.lam_per_s == pytest.approx(1.0)
    assert ControlParams(lam=0.1, control_period_s=0.05).lam_per_s == pytest.approx(2.0)


# ---------------------------------------------------------------- eq 19
def test_desired_heading_is_the_force_direction():
    f = np.array([[1.0, 0.0], [0.0, -2.0], [-3.0, 0.0], [1.0, 1.0]])
    np.testing.assert_allclose(desired_heading(f), [0.0, -math.pi / 2, math.pi, math.pi / 4])


# ---------------------------------------------------------------- eq 21
def test_velocity_update_hand_values():
    # v = exp(-damping dt) v_prev + eta F dt; damping 1 /s, dt 0.1 s, eta 0.2, F = (1, 0)
    v = velocity_update([0.05, 0.0], [1.0, 0.0], 0.1, 0.2, 1.0, 0.1)
    np.testing.assert_allclose(v, [math.exp(-0.1) * 0.05 + 0.02, 0.0], rtol=1e-12)
    # damping 0 is eq 21 exactly as printed
    v = velocity_update([0.01, 0.02], [0.5, -1.0], 0.1, 0.2, 0.0, 1.0)
    np.testing.assert_allclose(v, [0.01 + 0.01, 0.02 - 0.02], atol=1e-15)


def test_velocity_norm_is_capped_at_top_speed():
    v = velocity_update([0.0, 0.0], [300.0, 400.0], 0.1, 0.2, 1.0, 0.1)
    np.testing.assert_allclose(v, [0.06, 0.08], rtol=1e-12)  # direction kept, |v| = 0.1


def test_forward_speed_projects_on_the_heading():
    assert forward_speed([0.06, 0.08], 0.0, 0.1) == pytest.approx(0.06)
    assert forward_speed([0.06, 0.08], math.pi / 2, 0.1) == pytest.approx(0.08)
    assert forward_speed([0.06, 0.08], math.pi, 0.1) == 0.0  # no reversing by default
    assert forward_speed([0.06, 0.08], math.pi, 0.1, allow_reverse=True) == pytest.approx(-0.06)
    assert forward_speed([0.5, 0.0], math.pi, 0.1, allow_reverse=True) == pytest.approx(-0.1)


def test_motion_step_hand_values():
    p = ControlParams()  # eta 0.2, damping 1 /s, lam 0.1 per 0.1 s, v_max 0.1, omega_max 1
    # Force (0.3, 0.4) on a robot at theta = 0 from rest, dt = 0.1:
    #   v_des = 0.2 * (0.3, 0.4) * 0.1 = (0.006, 0.008); theta_d = atan2(0.4, 0.3) = 0.9273
    #   omega = -1 * (0 - 0.9273) = 0.9273 (under the 1 rad/s limit); v_fwd = 0.006
    v_fwd, omega, theta_d, v_des, mem = motion_step(np.zeros(2), np.array([0.3, 0.4]), 0.0, 0.1, p)
    np.testing.assert_allclose(v_des, [0.006, 0.008], rtol=1e-12)
    assert theta_d == pytest.approx(math.atan2(0.4, 0.3))
    assert omega == pytest.approx(math.atan2(0.4, 0.3))
    assert v_fwd == pytest.approx(0.006)
    # The memory is what the body was told to do (along the heading), not the sideways part.
    np.testing.assert_allclose(mem, [0.006, 0.0], atol=1e-15)


def test_no_force_keeps_heading_and_coasts_down():
    p = ControlParams()
    v_fwd, omega, theta_d, _v, mem = motion_step(np.array([0.0, 0.05]), np.zeros(2), math.pi / 2, 0.1, p)
    assert omega == 0.0 and theta_d == pytest.approx(math.pi / 2)
    assert v_fwd == pytest.approx(0.05 * math.exp(-0.1))


def test_speed_and_turn_limits_under_huge_forces():
    ctrl = Controller(ControlParams(), EQ9)
    rng = np.random.default_rng(3)
    theta = 0.0
    for _ in range(200):
        f_dir = rng.uniform(-math.pi, math.pi)
        # a coincident neighbour gives the largest line-up force (400 / 0.05 m softening)
        nb = np.array([[0.0, 0.0]]) + 1e-6 * np.array([[math.cos(f_dir), math.sin(f_dir)]])
        obs = Observation(t=0.0, pose=np.array([0.0, 0.0, theta]), velocity=np.zeros(2),
                          wind=np.array([5.0, 0.0]), gas=0.0, detection=False,
                          ranges=np.array([0.18]), range_angles=np.array([f_dir]))
        cmd, _d = ctrl.step(obs, nb, 0.1)
        assert 0.0 <= cmd.v <= 0.1 + 1e-12
        assert abs(cmd.omega) <= 1.0 + 1e-12
        theta = wrap_angle(theta + 0.1 * cmd.omega)


def test_motion_step_is_vectorised_over_robots():
    p = ControlParams()
    forces = np.array([[0.3, 0.4], [-1.0, 0.0], [0.0, 0.0]])
    thetas = np.array([0.0, 3.1, -1.0])
    vprev = np.array([[0.0, 0.0], [0.01, 0.0], [0.0, 0.02]])
    batch = motion_step(vprev, forces, thetas, 0.1, p)
    for i in range(3):
        one = motion_step(vprev[i], forces[i], thetas[i], 0.1, p)
        for b, o in zip(batch, one):
            np.testing.assert_allclose(b[i], o, rtol=1e-12, atol=1e-15)


# ---------------------------------------------------------------- eq 17
def test_upwind_force_switch_and_threshold():
    wind = np.array([5.0, 0.0])
    # |F_cr| <= F_th: -alpha U = -0.1 * (5, 0)
    np.testing.assert_allclose(upwind_force([0.0, 0.0], wind, 0.01, 0.1), [-0.5, 0.0])
    np.testing.assert_allclose(upwind_force([0.006, 0.008], wind, 0.01, 0.1), [-0.5, 0.0])  # |F| = F_th
    # |F_cr| > F_th: nothing
    np.testing.assert_allclose(upwind_force([0.0, 0.011], wind, 0.01, 0.1), [0.0, 0.0])
    # switched off: nothing, settled or not
    np.testing.assert_allclose(upwind_force([0.0, 0.0], wind, 0.01, 0.1, enabled=False), [0.0, 0.0])
    # per robot, each with its own wind
    f = upwind_force(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[0.0, 2.0], [3.0, 0.0]]), 0.01, 0.5)
    np.testing.assert_allclose(f, [[0.0, -1.0], [0.0, 0.0]])


def _obs(wind=(5.0, 0.0), theta=0.0):
    return Observation(t=0.0, pose=np.array([0.0, 0.0, theta]), velocity=np.zeros(2), wind=np.array(wind),
                       gas=0.0, detection=False, ranges=np.zeros(0), range_angles=np.zeros(0))


def test_controller_eq17_and_eq18():
    # Alone and settled (F_cr = 0): with the switch on, F_G = -alpha U and the robot heads up-wind.
    on = Controller(ControlParams(upwind=True, alpha=0.1, f_th=0.01), EQ9)
    _c, d = on.step(_obs(), None, 0.1)
    np.testing.assert_allclose(d["f_goal"], [-0.5, 0.0])
    np.testing.assert_allclose(d["f_total"], np.add(d["f_cr"], d["f_obs"]) + d["f_goal"])  # eq 18
    assert abs(d["theta_d"]) == pytest.approx(math.pi)
    # A neighbour inside D1 cross-wind: |F_cr| > F_th, no goal force.
    _c, d = on.step(_obs(), np.array([[0.0, 0.2]]), 0.1)
    assert d["f_cr_norm"] > 0.01 and d["f_goal"] == [0.0, 0.0]
    # Default (the paper's evaluation runs): off.
    off = Controller(ControlParams(), EQ9)
    _c, d = off.step(_obs(), None, 0.1)
    assert d["f_goal"] == [0.0, 0.0] and d["f_total"] == [0.0, 0.0]


def test_controller_keeps_last_wind_direction_in_a_calm():
    ctrl = Controller(ControlParams(), EQ9)
    ctrl.step(_obs(wind=(0.0, 3.0)), None, 0.1)
    _c, d = ctrl.step(_obs(wind=(0.0, 0.0)), None, 0.1)
    assert d["wind_dir"] == [0.0, 1.0]
    # calm: D1 at the law's lowest fitted wind (0.1 m/s) = 2.28 e^-0.23 - 0.003 + 0.52
    assert d["d1_m"] == pytest.approx(2.28 * math.exp(-0.23) - 0.003 + 0.52)
    _c, d = ctrl.step(_obs(wind=(float("nan"), 1.0)), None, 0.1)
    assert d["wind_dir"] == [0.0, 1.0]
    ctrl.reset()
    _c, d = ctrl.step(_obs(wind=(0.0, 0.0)), None, 0.1)
    assert d["wind_dir"] == [1.0, 0.0]


def test_controller_heading_short_way_end_to_end():
    # Facing theta = 3.1 rad, pushed toward world angle -3.1 rad by an obstacle: the wall lies in
    # the opposite world direction -3.1 + pi, i.e. at robot-frame beam angle -3.1 + pi - 3.1.
    # Eq 19 gives theta_d = -3.1, eq 20 omega = lambda' (2 pi - 6.2) = +0.0832 rad/s (short way).
    ctrl = Controller(ControlParams(), EQ9)
    beam = -3.1 + math.pi - 3.1
    obs = Observation(t=0.0, pose=np.array([0.0, 0.0, 3.1]), velocity=np.zeros(2), wind=np.array([5.0, 0.0]),
                      gas=0.0, detection=False, ranges=np.array([0.25]), range_angles=np.array([beam]))
    cmd, d = ctrl.step(obs, None, 0.1)
    assert wrap_angle(d["theta_d"] + 3.1) == pytest.approx(0.0, abs=1e-12)
    assert cmd.omega == pytest.approx(ControlParams().lam_per_s * (TWO_PI - 6.2))
    # The push is almost along the heading (0.083 rad off), so the robot also moves forward.
    assert cmd.v > 0
