"""Whole-swarm behaviour of the control law in a pure numpy simulation (tests/control/swarm_sim.py):
eqs 12-15 + 19-21 on unicycles, no Zenoh, no obstacles. Line: spread and every gap within 10 % of D1."""

import math

import numpy as np
import pytest

from swarmd.control import ControlParams, formation_error, is_line

from .swarm_sim import release, simulate


def line_ok(run, tol=0.10):
    m = run.metrics()
    return m, m["along_wind_spread_m"] <= tol * run.d1_m and m["gap_max_rel_error"] <= tol


@pytest.mark.parametrize("seed", range(5))
def test_three_robots_line_up_cross_wind(seed):
    # Released in a strip 0.5 m deep along the wind (less than D2 = 0.555 m at 5 m/s, the reach
    # of eq 13) and 1 m wide, random headings.
    rng = np.random.default_rng(seed)
    run = simulate(release(3, rng, 0.5, 1.0), rng.uniform(-math.pi, math.pi, 3), wind=(5.0, 0.0), seconds=60)
    m, ok = line_ok(run)
    assert ok, m
    assert run.d1_m == pytest.approx(2.28 * math.exp(-11.5) - 0.15 + 0.52)  # eq 9 at 5 m/s
    assert run.time_to_line_s is not None and run.time_to_line_s < 30
    assert run.max_speed <= 0.1 + 1e-12 and run.max_turn <= 1.0 + 1e-12


@pytest.mark.parametrize("seed", range(3))
def test_ten_robots_line_up_cross_wind(seed):
    # The launcher's default release square for 10 robots: side max(1, 0.4 sqrt(10)) = 1.26 m.
    rng = np.random.default_rng(100 + seed)
    run = simulate(release(10, rng, 1.26, 1.26), rng.uniform(-math.pi, math.pi, 10), wind=(5.0, 0.0), seconds=90)
    m, ok = line_ok(run)
    assert ok, m
    assert m["n_groups"] == 1
    assert m["line_length_m"] == pytest.approx(9 * run.d1_m, rel=0.1)


def test_line_follows_an_oblique_wind_and_the_law():
    # Wind 1 m/s toward 120 degrees: D1 = eq 9 (1 m/s) = 0.718 m, and the line forms across it.
    rng = np.random.default_rng(5)
    wind = np.array([math.cos(math.radians(120)), math.sin(math.radians(120))])
    run = simulate(release(4, rng, 0.7, 0.7), rng.uniform(-math.pi, math.pi, 4), wind=wind, seconds=120)
    assert run.d1_m == pytest.approx(2.28 * math.exp(-2.3) - 0.03 + 0.52)
    m, ok = line_ok(run)
    assert ok, m
    # The line's direction is perpendicular to the wind.
    pos = run.positions - run.positions.mean(axis=0)
    _u, _s, vt = np.linalg.svd(pos)
    assert abs(float(vt[0] @ wind)) < 0.1


def test_fixed_d1_sets_the_spacing():
    # The paper's evaluation runs fix D1 (section 4.1.4): 1 m at 0.5 m/s.
    params = ControlParams(d1_m=1.0, delta_d_m=2.6)
    rng = np.random.default_rng(2)
    run = simulate(release(3, rng, 1.0, 1.5), rng.uniform(-math.pi, math.pi, 3), wind=(0.5, 0.0),
                   params=params, seconds=120)
    assert run.d1_m == 1.0
    m, ok = line_ok(run)
    assert ok, m


STAIRCASE = np.array([[0.0, 0.0], [0.0, 0.37002309661340493], [-0.8, 0.5 * 0.37002309661340493]])


def test_eq13_as_printed_does_not_reach_beyond_d2():
    # The printed law's blind spot (x_reach="d2"): a robot more than D2 down-wind of the others
    # but within D1 of them cross-wind is held cross-wind (eq 12) and never pulled along the wind
    # (eq 13 is zero for |X| > D2). Two robots already in line at D1; the third 0.8 m (2.2 D1 > D2)
    # behind.
    params = ControlParams(x_reach="d2")
    run = simulate(STAIRCASE, np.full(3, math.pi / 2), wind=(5.0, 0.0), params=params, seconds=60)
    m = run.metrics()
    assert m["along_wind_spread_m"] > 1.5 * run.d1_m, m  # still behind
    assert not is_line(run.positions, run.wind, run.d1_m)


def test_eq13_reaching_delta_d_closes_the_staircase():
    # The default x_reach="delta_d": the same start ends as one line.
    assert ControlParams().x_reach == "delta_d"
    run = simulate(STAIRCASE, np.full(3, math.pi / 2), wind=(5.0, 0.0), seconds=60)
    m, ok = line_ok(run)
    assert ok, m


def test_hyperball_three_robots_make_a_triangle_not_a_line():
    params = ControlParams(formation="hyperball")
    for seed in range(3):
        rng = np.random.default_rng(seed)
        run = simulate(release(3, rng, 1.0, 1.0), rng.uniform(-math.pi, math.pi, 3), params=params, seconds=60)
        d = np.linalg.norm(run.positions[:, None] - run.positions[None], axis=-1)[np.triu_indices(3, 1)]
        np.testing.assert_allclose(d, run.d1_m, rtol=0.05)  # equilateral, side D1
        assert not is_line(run.positions, run.wind, run.d1_m)
        assert run.metrics()["along_wind_spread_m"] > 0.5 * run.d1_m


def test_hyperball_ten_robots_cluster_not_a_line():
    params = ControlParams(formation="hyperball")
    rng = np.random.default_rng(1)
    run = simulate(release(10, rng, 1.26, 1.26), rng.uniform(-math.pi, math.pi, 10), params=params, seconds=90)
    m = run.metrics()
    assert not is_line(run.positions, run.wind, run.d1_m)
    assert m["along_wind_spread_m"] > 1.0 * run.d1_m and m["n_groups"] == 1
    # A 2-D cluster: robots packed with nearest neighbours around (somewhat inside) D1.
    dist = np.linalg.norm(run.positions[:, None] - run.positions[None], axis=-1)
    np.fill_diagonal(dist, np.inf)
    nn = dist.min(axis=1) / run.d1_m
    assert np.all((nn > 0.6) & (nn < 1.1)), nn
    # Same start, line law: a line.
    rng = np.random.default_rng(1)
    line = simulate(release(10, rng, 1.26, 1.26), rng.uniform(-math.pi, math.pi, 10), seconds=90)
    assert line_ok(line)[1]


def test_simulation_is_deterministic():
    rng = np.random.default_rng(9)
    pos, th = release(5, rng, 1.0, 1.0), rng.uniform(-math.pi, math.pi, 5)
    a = simulate(pos, th, seconds=10)
    b = simulate(pos, th, seconds=10)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert formation_error(a.positions, a.wind, a.d1_m) == formation_error(b.positions, b.wind, b.d1_m)
