"""Cross-wind line-up forces, eqs 10-15, against numbers worked out by hand from the printed formulas.

Setting used throughout (unless a test says otherwise): wind along world +x, so the wind frame
(eq 10) is the world frame; D1 = 0.5 m, D2 = 0.75 m, mu1 = 2, mu2 = mu3 = 1. With
X_ij = x_i - x_j, Y_ij = y_i - y_j and |p_ij|^2 = X_ij^2 + Y_ij^2:

    eq 12  Fy = -mu (|Y_ij| - D1) / |p_ij|^2 * sign(Y_ij),  mu = mu1 if |Y| < D1, mu2 if D1 < |Y| < D2, else 0
    eq 13  Fx = -mu3 X_ij / |p_ij|^2                         if |X| < D2, else 0
"""

import math

import numpy as np
import pytest

from swarmd.driver import Observation
from swarmd.control import (
    ControlParams,
    Controller,
    hyperball_force,
    lineup_force,
    lineup_pair_forces,
    neighbour_mask,
    swarm_formation_forces,
)
from swarmd.law import EQ9

D1, D2 = 0.5, 0.75
MU1, MU2, MU3 = 2.0, 1.0, 1.0
WIND_X = np.array([1.0, 0.0])


def force_on_origin(*neighbours, wind_dir=WIND_X):
    """F_cr on a robot at the origin from neighbours at the given world positions."""
    p_ij = -np.array(neighbours, dtype=float)  # p_i - p_j with p_i = 0
    return lineup_force(p_ij, wind_dir, D1, D2, MU1, MU2, MU3)


def test_repulsion_inside_d1_and_x_attraction():
    # j at (0.1, 0.3): X = -0.1, Y = -0.3, |p|^2 = 0.10.
    # Fy = -2 (0.3 - 0.5) / 0.10 * (-1) = -4   (away from j, which is at +y)
    # Fx = -1 (-0.1) / 0.10 = +1                (toward j, which is at +x)
    f = force_on_origin((0.1, 0.3))
    np.testing.assert_allclose(f, [1.0, -4.0], rtol=1e-12)


def test_attraction_between_d1_and_d2():
    # j at (0, 0.6): X = 0, Y = -0.6, |p|^2 = 0.36; 0.5 < 0.6 < 0.75 so mu2 applies.
    # Fy = -1 (0.6 - 0.5) / 0.36 * (-1) = +0.2777...  (toward j)
    f = force_on_origin((0.0, 0.6))
    np.testing.assert_allclose(f, [0.0, 0.1 / 0.36], rtol=1e-12)


def test_no_force_at_the_desired_spacing():
    # |Y| = D1 exactly and X = 0: the bracket of eq 12 vanishes, eq 13 too.
    np.testing.assert_allclose(force_on_origin((0.0, D1)), [0.0, 0.0], atol=1e-15)


def test_zero_beyond_d2_in_both_axes():
    # j at (0.8, 0.8): |X| and |Y| both beyond D2 = 0.75.
    np.testing.assert_allclose(force_on_origin((0.8, 0.8)), [0.0, 0.0], atol=0)


def test_eq13_cuts_off_beyond_d2_while_eq12_still_acts():
    # j at (0.8, 0.3): |X| = 0.8 > D2 so Fx = 0; |Y| = 0.3 < D1 so
    # Fy = -2 (0.3 - 0.5) / (0.64 + 0.09) * (-1) = -0.4 / 0.73
    f = force_on_origin((0.8, 0.3))
    np.testing.assert_allclose(f, [0.0, -0.4 / 0.73], rtol=1e-12)


def test_x_reach_extends_eq13_to_delta_d():
    # Same neighbour (0.8, 0.3) with eq 13 reaching Delta_d = 1.25 m: Fx = -1 (-0.8) / 0.73.
    p_ij = -np.array([[0.8, 0.3]])
    f = lineup_force(p_ij, WIND_X, D1, D2, MU1, MU2, MU3, x_reach=1.25)
    np.testing.assert_allclose(f, [0.8 / 0.73, -0.4 / 0.73], rtol=1e-12)
    # the Controller passes Delta_d by default, D2 with x_reach="d2"
    for x_reach, fx in (("delta_d", 0.8 / 0.73), ("d2", 0.0)):
        ctrl = Controller(ControlParams(d1_m=D1, x_reach=x_reach), EQ9)  # Delta_d = 1.25 m
        _c, diag = ctrl.step(_obs(0.0, 0.0), np.array([[0.8, 0.3]]), 0.1)
        np.testing.assert_allclose(diag["f_cr"], [fx, -0.4 / 0.73], rtol=1e-12, atol=1e-15)
    # ... and none once |X| = 1.3 m is beyond the reach
    f = lineup_force(-np.array([[1.3, 0.3]]), WIND_X, D1, D2, MU1, MU2, MU3, x_reach=1.25)
    assert f[0] == 0.0


def test_three_robots_forces_sum_eq15():
    # i at the origin, j1 at (0.1, 0.3), j2 at (-0.2, -0.6).
    # j1 as above: (1, -4).
    # j2: X = 0.2, Y = 0.6, |p|^2 = 0.40; |Y| in (D1, D2): Fy = -1 (0.1) / 0.40 * (+1) = -0.25,
    #     Fx = -1 (0.2) / 0.40 = -0.5.
    f = force_on_origin((0.1, 0.3), (-0.2, -0.6))
    np.testing.assert_allclose(f, [1.0 - 0.5, -4.0 - 0.25], rtol=1e-12)


def test_three_robot_swarm_matches_hand_values_for_every_robot():
    pos = np.array([[0.0, 0.0], [0.1, 0.3], [-0.2, -0.6]])
    params = ControlParams(d1_m=D1, d2_factor=1.5)  # D2 = 0.75, Delta_d = max(1, 2.5 D1) = 1.25
    f = swarm_formation_forces(pos, [5.0, 0.0], params, EQ9)
    # robot 0: see test_three_robots_forces_sum_eq15.
    # robot 1 from 0: the mirror of robot 0 from 1, (-1, +4).
    #   from 2: X = 0.3, Y = 0.9 > D2 so Fy = 0; |p|^2 = 0.90, Fx = -0.3 / 0.9.
    # robot 2 from 0: (+0.5, +0.25) (mirror of the j2 term above); from 1: Fx = +0.3 / 0.9, Fy = 0.
    expected = np.array(
        [
            [0.5, -4.25],
            [-1.0 - 0.3 / 0.9, 4.0],
            [0.5 + 0.3 / 0.9, 0.25],
        ]
    )
    np.testing.assert_allclose(f, expected, rtol=1e-12)
    # Every pair force is equal and opposite, so the swarm's net force is zero.
    np.testing.assert_allclose(f.sum(axis=0), [0.0, 0.0], atol=1e-12)


def test_forces_live_in_the_wind_frame():
    # Wind toward world +y: the wind frame's X is world +y and its Y is world -x (eq 10).
    # A neighbour at world (-0.3, 0.1) is then at wind-frame (0.1, 0.3), the first case above:
    # wind-frame force (1, -4) -> world  1 * (0, 1) + (-4) * (-1, 0) = (4, 1).
    f = force_on_origin((-0.3, 0.1), wind_dir=np.array([0.0, 1.0]))
    np.testing.assert_allclose(f, [4.0, 1.0], rtol=1e-12)


def test_oblique_wind_rotates_the_result():
    # Rotating the wind and the neighbour together by 30 degrees rotates the force by the same.
    a = math.radians(30)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    f = force_on_origin(rot @ np.array([0.1, 0.3]), wind_dir=rot @ WIND_X)
    np.testing.assert_allclose(f, rot @ np.array([1.0, -4.0]), rtol=1e-12)


def test_pair_forces_and_mask():
    p_ij = -np.array([[0.1, 0.3], [0.0, 0.6]])
    pair = lineup_pair_forces(p_ij, WIND_X, D1, D2, MU1, MU2, MU3)
    np.testing.assert_allclose(pair, [[1.0, -4.0], [0.0, 0.1 / 0.36]], rtol=1e-12)
    masked = lineup_force(p_ij, WIND_X, D1, D2, MU1, MU2, MU3, mask=np.array([False, True]))
    np.testing.assert_allclose(masked, [0.0, 0.1 / 0.36], rtol=1e-12)


def test_neighbour_mask_uses_delta_d_and_drops_non_finite():
    p_ij = np.array([[0.3, 0.4], [0.6, 0.8], [0.61, 0.8], [np.nan, 0.0], [np.inf, 0.0]])
    np.testing.assert_array_equal(neighbour_mask(p_ij, 1.0), [True, True, False, False, False])


def test_coincident_robots_give_finite_bounded_forces():
    # |p_ij| is floored at softening * D1 = 0.05 m, so |F| <= mu1 D1 / (0.05)^2 = 400.
    for offset in ([0.0, 0.0], [1e-12, 0.0], [0.0, -1e-300], [1e-9, 1e-9]):
        f = lineup_force(np.array([offset]), WIND_X, D1, D2, MU1, MU2, MU3, softening=0.1)
        assert np.all(np.isfinite(f)), (offset, f)
        assert np.linalg.norm(f) <= MU1 * D1 / 0.05**2 + 1e-9
    # Exactly on top: eq 12 at Y = 0 repels with the full bounded magnitude mu1 D1 / (0.05)^2.
    f0 = lineup_force(np.zeros((1, 2)), WIND_X, D1, D2, MU1, MU2, MU3, softening=0.1)
    assert np.linalg.norm(f0) == pytest.approx(MU1 * D1 / 0.05**2)
    hb = hyperball_force(np.zeros((1, 2)), D1, 1.25, MU1, MU2, 0.1)
    assert np.all(np.isfinite(hb)) and np.linalg.norm(hb) == pytest.approx(MU1 * D1 / 0.05**2)


def test_same_cross_wind_coordinate_repels_along_the_wind_side():
    # Y = 0 exactly with X != 0: eq 12 is undefined (Y/|Y|); the robots are pushed apart
    # cross-wind in opposite directions (sign(X) decides), so the pair separates.
    f_i = force_on_origin((0.2, 0.0))  # X_ij = -0.2
    f_j = lineup_force(np.array([[0.2, 0.0]]), WIND_X, D1, D2, MU1, MU2, MU3)  # X_ji = +0.2
    # |Fy| = 2 * 0.5 / 0.04 = 25
    assert abs(f_i[1]) == pytest.approx(25.0) and abs(f_j[1]) == pytest.approx(25.0)
    assert np.sign(f_i[1]) == -np.sign(f_j[1])


def test_hyperball_pair_hand_values():
    # Isotropic on |p|: j at (0.3, 0.4), |p| = 0.5 = D1: no force; at (0.0, 0.3): repulsion
    # -2 (0.3 - 0.5) / 0.09 along p_ij / |p_ij| = (0, -1): (0, -4.444...).
    # At (0.0, 0.9) (beyond D2 = 0.75 but inside the outer radius 1.25): attraction
    # -1 (0.9 - 0.5) / 0.81 along (0, -1): (0, +0.4938...).
    p_ij = -np.array([[0.3, 0.4], [0.0, 0.3], [0.0, 0.9], [0.0, 1.3]])
    from swarmd.control import hyperball_pair_forces

    pair = hyperball_pair_forces(p_ij, D1, 1.25, MU1, MU2, 0.1)
    np.testing.assert_allclose(
        pair, [[0.0, 0.0], [0.0, -2 * 0.2 / 0.09], [0.0, 0.4 / 0.81], [0.0, 0.0]], atol=1e-12
    )


def _obs(x, y, wind=(5.0, 0.0), theta=0.0, ranges=(), angles=()):
    return Observation(
        t=0.0,
        pose=np.array([x, y, theta]),
        velocity=np.zeros(2),
        wind=np.array(wind, dtype=float),
        gas=0.0,
        detection=False,
        ranges=np.array(ranges, dtype=float),
        range_angles=np.array(angles, dtype=float),
    )


@pytest.mark.parametrize("formation", ["line", "hyperball"])
def test_controller_and_swarm_function_agree(formation):
    # One implementation for one robot and for the swarm: the Controller's F_cr for each robot
    # equals the row of swarm_formation_forces, with the spacing law at 2 m/s.
    rng = np.random.default_rng(7)
    pos = rng.uniform(0, 1.5, size=(6, 2))
    wind = np.array([1.2, -1.6])  # 2 m/s
    params = ControlParams(formation=formation)
    swarm = swarm_formation_forces(pos, wind, params, EQ9)
    for i in range(len(pos)):
        ctrl = Controller(params, EQ9)
        _cmd, diag = ctrl.step(_obs(*pos[i], wind=wind), np.delete(pos, i, axis=0), 0.1)
        np.testing.assert_allclose(diag["f_cr"], swarm[i], rtol=1e-12, atol=1e-12)
        assert diag["d1_m"] == pytest.approx(2.28 * math.exp(-2.3 * 2.0) - 0.03 * 2.0 + 0.52)


def test_controller_ignores_non_finite_and_far_neighbours():
    ctrl = Controller(ControlParams(d1_m=D1), EQ9)
    near = [0.1, 0.3]
    _c, diag = ctrl.step(_obs(0.0, 0.0), np.array([near, [np.nan, 0.0], [5.0, 5.0]]), 0.1)
    np.testing.assert_allclose(diag["f_cr"], [1.0, -4.0], rtol=1e-12)
    assert diag["n_neighbours"] == 1


def test_controller_with_a_coincident_neighbour_commands_finite_motion():
    ctrl = Controller(ControlParams(), EQ9)
    cmd, diag = ctrl.step(_obs(1.0, 1.0), np.array([[1.0, 1.0]]), 0.1)
    assert math.isfinite(cmd.v) and math.isfinite(cmd.omega)
    assert all(math.isfinite(x) for x in diag["f_total"])
