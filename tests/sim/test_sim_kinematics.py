import math

import numpy as np
import pytest

from swarmd.driver import Command
from sim.kinematics import integrate, limit_speeds
from sim.world import World

OPEN = {"laser": {"enabled": False}}


def test_straight_line_exact():
    p = integrate(np.array([[1.0, 2.0, math.pi / 2]]), np.array([0.5]), np.array([0.0]), 2.0)
    np.testing.assert_allclose(p[0], [1.0, 3.0, math.pi / 2], atol=1e-12)


def test_arc_is_exact_circle():
    # v = 1, omega = 1 for pi/2 s: a quarter of the unit circle, from (0,0) heading +x to (1,1) heading +y
    p = integrate(np.array([[0.0, 0.0, 0.0]]), np.array([1.0]), np.array([1.0]), math.pi / 2)
    np.testing.assert_allclose(p[0], [1.0, 1.0, math.pi / 2], atol=1e-12)


def test_limits_saturate_and_ramp():
    v, w = limit_speeds(np.array([0.0]), np.array([0.0]), np.array([5.0]), np.array([-5.0]), 0.1,
                        v_max=0.1, omega_max=1.0, a_max=0.2, alpha_max=2.0)
    assert v[0] == pytest.approx(0.02) and w[0] == pytest.approx(-0.2)


def test_world_straight_line_reaches_v_max():
    w = World(OPEN, seed=0)
    w.add_robot("a", (10.0, 20.0, 0.0))
    for _ in range(100):  # 10 s
        w.step({"a": Command(1.0, 0.0)})
    # ramp 0 -> 0.1 m/s at 0.2 m/s^2: ticks at 0.02, 0.04, 0.06, 0.08, then 96 ticks at 0.1
    expected = 0.1 * (0.02 + 0.04 + 0.06 + 0.08) + 0.1 * 0.1 * 96
    pose = w.poses()["a"]
    assert pose[0] - 10.0 == pytest.approx(expected, abs=1e-9)
    assert pose[1] == pytest.approx(20.0) and pose[2] == pytest.approx(0.0)
    obs = w.observe("a")
    np.testing.assert_allclose(obs.velocity, [0.1, 0.0])


def test_world_turn_in_place():
    w = World(OPEN, seed=0)
    w.add_robot("a", (10.0, 20.0, 0.0))
    turned = 0.0
    for _ in range(40):
        w.step({"a": Command(0.0, 1.0)})
        turned += w.observe("a").velocity[1] * w.dt
    pose = w.poses()["a"]
    np.testing.assert_allclose(pose[:2], [10.0, 20.0], atol=1e-12)
    assert pose[2] == pytest.approx((turned + math.pi) % (2 * math.pi) - math.pi)
    assert turned == pytest.approx(0.1 * (0.2 + 0.4 + 0.6 + 0.8) + 0.1 * 36)
    # missing from the dict = STOP: decelerates at alpha_max
    w.step({})
    assert w.observe("a").velocity[1] == pytest.approx(0.8)
