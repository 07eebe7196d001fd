"""Whole-swarm behaviour of the control law, on the batch engine (sim/batch.py, the one brain for
every robot at once): eqs 12-15 + 19-21 on unicycles, the laser off and walls far away, so that
only the robot-to-robot law acts. Line: spread and every gap within 10 % of D1."""

import math

import numpy as np
import pytest

from sim.batch import BatchEngine
from sim.trial import TrialSetup
from swarmd.control import formation_error, is_line

CENTRE = np.array([20.0, 20.0])


def release(n: int, rng: np.random.Generator, depth_m: float, width_m: float, min_sep_m: float = 0.3) -> np.ndarray:
    """n positions uniformly in a depth x width rectangle (along x x along y), min_sep_m apart."""
    pos: list[np.ndarray] = []
    while len(pos) < n:
        c = rng.uniform((0.0, 0.0), (depth_m, width_m))
        if all(np.hypot(*(c - q)) >= min_sep_m for q in pos):
            pos.append(c)
    return np.array(pos)


class Run:
    def __init__(self, outcome, wind):
        self.outcome = outcome
        self.positions = np.array(outcome["final_poses"])[:, :2]
        self.d1_m = outcome["d1_m"]
        self.wind = np.asarray(wind, dtype=float)
        traj = np.array([r[6:8] for r in outcome["trajectory"]], dtype=float)
        self.max_speed = float(np.abs(traj[:, 0]).max())
        self.max_turn = float(np.abs(traj[:, 1]).max())
        self.time_to_formation_s = outcome["time_to_formation_s"]

    def metrics(self):
        return formation_error(self.positions, self.wind, self.d1_m)


def simulate(positions, headings, wind=(5.0, 0.0), control=None, seconds=120.0, formation="line", d1=None) -> Run:
    wind = np.asarray(wind, dtype=float)
    world = {"arena": {"width_m": 40.0, "height_m": 40.0}, "plume": {"source_xy": [1.0, 20.0]},
             "wind": {"speed_mps": float(np.hypot(*wind)), "direction_rad": float(np.arctan2(wind[1], wind[0]))},
             "laser": {"enabled": False}, "robot": {"radius_m": 0.05}}
    pos = np.asarray(positions, dtype=float)
    pos = pos - pos.mean(axis=0) + CENTRE
    poses = np.column_stack([pos, np.asarray(headings, dtype=float)])
    engine = BatchEngine(len(pos), world, control=control or {})
    out = engine.run_trial(TrialSetup(seed=0, seconds=seconds, formation=formation, d1_m=d1, initial_poses=poses.tolist()))
    return Run(out, wind)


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
    assert run.time_to_formation_s is not None and run.time_to_formation_s < 40
    assert run.max_speed <= 0.1 + 1e-12 and run.max_turn <= 1.0 + 1e-12


@pytest.mark.parametrize("seed", range(3))
def test_ten_robots_line_up_cross_wind(seed):
    # The default release square for 10 robots: side max(0.8, 0.4 sqrt(10)) = 1.26 m.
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
    rng = np.random.default_rng(2)
    run = simulate(release(3, rng, 1.0, 1.5), rng.uniform(-math.pi, math.pi, 3), wind=(0.5, 0.0),
                   control={"delta_d_m": 2.6}, d1=1.0, seconds=120)
    assert run.d1_m == 1.0
    m, ok = line_ok(run)
    assert ok, m


STAIRCASE = np.array([[0.0, 0.0], [0.0, 0.37002309661340493], [-0.8, 0.5 * 0.37002309661340493]])


def test_eq13_as_printed_does_not_reach_beyond_d2():
    # The printed law's blind spot (x_reach="d2"): a robot more than D2 down-wind of the others
    # but within D1 of them cross-wind is held cross-wind (eq 12) and never pulled along the wind
    # (eq 13 is zero for |X| > D2). Two robots already in line at D1; the third 0.8 m (2.2 D1 > D2)
    # behind.
    run = simulate(STAIRCASE, np.full(3, math.pi / 2), wind=(5.0, 0.0), control={"x_reach": "d2"}, seconds=60)
    m = run.metrics()
    assert m["along_wind_spread_m"] > 1.5 * run.d1_m, m  # still behind
    assert not is_line(run.positions, run.wind, run.d1_m)


def test_eq13_reaching_delta_d_closes_the_staircase():
    # The default x_reach="delta_d": the same start ends as one line.
    run = simulate(STAIRCASE, np.full(3, math.pi / 2), wind=(5.0, 0.0), seconds=60)
    m, ok = line_ok(run)
    assert ok, m


def test_hyperball_three_robots_make_a_triangle_not_a_line():
    for seed in range(3):
        rng = np.random.default_rng(seed)
        run = simulate(release(3, rng, 1.0, 1.0), rng.uniform(-math.pi, math.pi, 3), formation="hyperball", seconds=60)
        d = np.linalg.norm(run.positions[:, None] - run.positions[None], axis=-1)[np.triu_indices(3, 1)]
        np.testing.assert_allclose(d, run.d1_m, rtol=0.05)  # equilateral, side D1
        assert not is_line(run.positions, run.wind, run.d1_m)
        assert run.metrics()["along_wind_spread_m"] > 0.5 * run.d1_m


def test_hyperball_ten_robots_cluster_not_a_line():
    rng = np.random.default_rng(1)
    start = release(10, rng, 1.26, 1.26), rng.uniform(-math.pi, math.pi, 10)
    run = simulate(*start, formation="hyperball", seconds=90)
    m = run.metrics()
    assert not is_line(run.positions, run.wind, run.d1_m)
    assert m["along_wind_spread_m"] > 1.0 * run.d1_m and m["n_groups"] == 1
    # A 2-D cluster: robots packed with nearest neighbours around (somewhat inside) D1.
    nn = run.outcome["formation_metric"]
    assert 0.6 < nn["nn_mean_m"] / run.d1_m < 1.1, nn
    # Same start, line law: a line.
    assert line_ok(simulate(*start, seconds=90))[1]


def test_simulation_is_deterministic():
    rng = np.random.default_rng(9)
    pos, th = release(5, rng, 1.0, 1.0), rng.uniform(-math.pi, math.pi, 5)
    a = simulate(pos, th, seconds=10)
    b = simulate(pos, th, seconds=10)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.outcome["trajectory"] == b.outcome["trajectory"]
