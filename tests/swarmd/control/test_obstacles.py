"""Robot-to-environment forces, eq 16: F_obs = sum_j c1 / |d_j|^n * Vec_j, Vec_j a unit vector from
the hit point of beam j toward the robot centre. Ranges are from the centre; d_j is the clearance
range_j - robot_radius."""

import math

import numpy as np
import pytest

from swarmd.driver import Observation
from swarmd.control import ControlParams, Controller, obstacle_force
from swarmd.errors import ConfigError
from swarmd.law import EQ9

R = 0.17  # robot radius: a beam reading 0.27 m leaves a clearance of 0.10 m -> 1 / 0.1^2 = 100


def test_wall_ahead_pushes_back():
    f = obstacle_force([0.27], [0.0], 0.0, c1=1.0, n=2, robot_radius=R)
    np.testing.assert_allclose(f, [-100.0, 0.0], rtol=1e-9, atol=1e-9)


def test_wall_to_the_left_pushes_right():
    f = obstacle_force([0.27], [math.pi / 2], 0.0, c1=1.0, n=2, robot_radius=R)
    np.testing.assert_allclose(f, [0.0, -100.0], atol=1e-9)


def test_force_is_in_the_world_frame():
    # Robot facing world -x (theta = pi) with a wall on its left (world -y): pushed toward +y.
    f = obstacle_force([0.27], [math.pi / 2], math.pi, c1=1.0, n=2, robot_radius=R)
    np.testing.assert_allclose(f, [0.0, 100.0], atol=1e-9)
    # Facing +y, wall ahead (world +y): pushed toward -y.
    f = obstacle_force([0.27], [0.0], math.pi / 2, c1=1.0, n=2, robot_radius=R)
    np.testing.assert_allclose(f, [0.0, -100.0], atol=1e-9)


def test_gain_and_even_exponent():
    # c1 = 0.5, n = 4: 0.5 / 0.1^4 = 5000.
    f = obstacle_force([0.27], [0.0], 0.0, c1=0.5, n=4, robot_radius=R)
    np.testing.assert_allclose(f, [-5000.0, 0.0], rtol=1e-9, atol=1e-6)


def test_closer_wall_wins_in_a_corridor():
    # Left wall 0.10 m clear, right wall 0.20 m clear: net 1/0.01 - 1/0.04 = 75 toward the right.
    f = obstacle_force([R + 0.10, R + 0.20], [math.pi / 2, -math.pi / 2], 0.0, robot_radius=R)
    np.testing.assert_allclose(f, [0.0, -75.0], atol=1e-9)
    # Centred: the two cancel.
    f = obstacle_force([R + 0.15, R + 0.15], [math.pi / 2, -math.pi / 2], 0.0, robot_radius=R)
    np.testing.assert_allclose(f, [0.0, 0.0], atol=1e-9)


def test_beams_without_return_or_beyond_influence_contribute_nothing():
    ranges = [np.inf, np.nan, 0.0, -1.0, R + 0.5]
    angles = np.linspace(-1, 1, 5)
    np.testing.assert_array_equal(obstacle_force(ranges, angles, 0.0, robot_radius=R, influence=0.15), [0.0, 0.0])
    # Without a cut-off (as printed) the 0.5 m clear beam counts: 1 / 0.25 = 4 back along +1 rad.
    f = obstacle_force(ranges, angles, 0.0, robot_radius=R, influence=None)
    np.testing.assert_allclose(f, [-4 * math.cos(1.0), -4 * math.sin(1.0)], rtol=1e-9)


def test_clearance_is_floored_so_the_force_stays_bounded():
    # A reading inside the robot's own radius (clearance < 0) uses min_clearance = 0.01: 1 / 1e-4.
    f = obstacle_force([0.05], [0.0], 0.0, robot_radius=R, min_clearance=0.01)
    np.testing.assert_allclose(f, [-1e4, 0.0], rtol=1e-9, atol=1e-6)


def test_no_beams_no_force_and_mismatched_beams_raise():
    np.testing.assert_array_equal(obstacle_force([], [], 0.0), [0.0, 0.0])
    with pytest.raises(ValueError):
        obstacle_force([1.0, 2.0], [0.0], 0.0)


def test_vectorised_over_robots():
    ranges = np.array([[0.27, np.inf], [np.inf, 0.27]])
    angles = np.array([0.0, math.pi / 2])
    f = obstacle_force(ranges, np.broadcast_to(angles, (2, 2)), np.array([0.0, 0.0]), robot_radius=R)
    np.testing.assert_allclose(f, [[-100.0, 0.0], [0.0, -100.0]], atol=1e-9)


def _obs(ranges, angles):
    return Observation(
        t=0.0, pose=np.array([0.0, 0.0, 0.0]), velocity=np.zeros(2), wind=np.array([5.0, 0.0]),
        gas=0.0, detection=False, ranges=np.asarray(ranges, dtype=float), range_angles=np.asarray(angles, dtype=float),
    )


def urg_scan_of_wall_ahead(distance_m: float, beams: int = 682):
    """A URG-04LX-like scan (682 beams over +-120 degrees) of a flat wall `distance_m` ahead."""
    a = np.linspace(-math.radians(120), math.radians(120), beams)
    cos = np.cos(a)
    r = np.where(cos > 1e-6, distance_m / np.where(cos > 1e-6, cos, 1.0), np.inf)
    return r, a


@pytest.mark.parametrize("beams", [1, 5, 682])
def test_per_beam_normalisation_makes_c1_independent_of_the_beam_count(beams):
    # M beams all seeing the same point 0.10 m clear: eq 16 / M = 100 whatever M.
    ranges, angles = np.full(beams, R + 0.10), np.zeros(beams)
    ctrl = Controller(ControlParams(obstacle_per_beam=True), EQ9)
    _c, diag = ctrl.step(_obs(ranges, angles), None, 0.1)
    np.testing.assert_allclose(diag["f_obs"], [-100.0, 0.0], rtol=1e-9, atol=1e-9)
    raw = Controller(ControlParams(obstacle_per_beam=False), EQ9)
    _c, diag = raw.step(_obs(ranges, angles), None, 0.1)
    np.testing.assert_allclose(diag["f_obs"], [-100.0 * beams, 0.0], rtol=1e-9, atol=1e-9)


def test_urg_wall_scan_hand_sum():
    # Wall 0.27 m ahead of the centre (0.10 m clear straight ahead). Influence 0.15 m keeps the
    # beams whose clearance 0.27 / cos(a) - 0.17 <= 0.15. Eq 16 summed by hand, then / 682.
    ranges, angles = urg_scan_of_wall_ahead(0.27)
    clear = ranges - R
    keep = np.isfinite(clear) & (clear <= 0.15)
    mag = 1.0 / np.maximum(clear[keep], 0.01) ** 2
    expected = -np.array([np.sum(mag * np.cos(angles[keep])), np.sum(mag * np.sin(angles[keep]))]) / 682
    ctrl = Controller(ControlParams(), EQ9)  # defaults: per-beam on, influence 0.15 m, radius 0.17 m
    _c, diag = ctrl.step(_obs(ranges, angles), None, 0.1)
    np.testing.assert_allclose(diag["f_obs"], expected, rtol=1e-9, atol=1e-12)
    assert diag["f_obs"][0] < 0 and abs(diag["f_obs"][1]) < 1e-9  # straight back, symmetric scan
    # The normalised push is of the order of the line-up forces (a few units), not hundreds.
    assert 1.0 < -diag["f_obs"][0] < 50.0


def test_controller_rejects_mismatched_beam_arrays():
    ctrl = Controller(ControlParams(), EQ9)
    with pytest.raises(ConfigError) as e:
        ctrl.step(_obs([1.0, 1.0], [0.0]), None, 0.1)
    assert e.value.field == "obs.ranges"
