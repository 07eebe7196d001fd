"""The formation metrics (swarmd/control/metrics.py) and the one "established" rule
(swarmd/control/formations.py)."""

import math

import numpy as np
import pytest

from swarmd.control.formations import EstablishLimits, EstablishmentDetector, formation_holds
from swarmd.control import formation_error, is_line
from swarmd.errors import ConfigError

WIND_X = np.array([5.0, 0.0])


def test_perfect_cross_wind_line_has_zero_error():
    pos = np.array([[2.0, 0.0], [2.0, 0.5], [2.0, 1.0], [2.0, 1.5]])
    m = formation_error(pos, WIND_X, 0.5)
    assert m["along_wind_spread_m"] == 0.0 and m["gap_rel_error"] == pytest.approx(0.0, abs=1e-12)
    assert m["error"] == pytest.approx(0.0, abs=1e-12) and m["n_groups"] == 1
    assert m["line_length_m"] == pytest.approx(1.5)
    assert is_line(pos, WIND_X, 0.5)


def test_hand_computed_metrics():
    # along-wind a = x = (0, 0.1, 0): spread 0.1 m. Cross-wind c = y sorted (0, 0.5, 1.1):
    # gaps 0.5, 0.6 -> relative errors 0, 0.2 -> mean 0.1, max 0.2. error = 0.1/0.5 + 0.1 = 0.3.
    pos = np.array([[0.0, 1.1], [0.1, 0.5], [0.0, 0.0]])
    m = formation_error(pos, WIND_X, 0.5)
    assert m["along_wind_spread_m"] == pytest.approx(0.1)
    assert m["gap_mean_m"] == pytest.approx(0.55)
    assert m["gap_rel_error"] == pytest.approx(0.1)
    assert m["gap_max_rel_error"] == pytest.approx(0.2)
    assert m["error"] == pytest.approx(0.3)
    assert not is_line(pos, WIND_X, 0.5)  # spread 0.2 D1 and a 20 % gap: beyond 10 %
    assert is_line(pos, WIND_X, 0.5, spread_tol=0.25, gap_tol=0.25)


def test_metrics_follow_the_wind_direction():
    # The same line, rotated with the wind by 40 degrees, scores the same.
    a = math.radians(40)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    pos = np.array([[0.0, 1.1], [0.1, 0.5], [0.0, 0.0]]) @ rot.T
    m = formation_error(pos, rot @ np.array([1.0, 0.0]), 0.5)
    assert m["error"] == pytest.approx(0.3)
    # A line along the wind is the worst: its spread is its length, its cross-wind gaps are zero.
    col = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]])
    m = formation_error(col, WIND_X, 0.5)
    assert m["along_wind_spread_m"] == pytest.approx(1.0) and m["gap_rel_error"] == pytest.approx(1.0)


def test_a_split_swarm_is_not_a_line():
    two_lines = np.array([[0.0, 0.0], [0.0, 0.5], [0.0, 3.0], [0.0, 3.5]])
    m = formation_error(two_lines, WIND_X, 0.5)
    assert m["n_groups"] == 2 and m["gap_max_rel_error"] == pytest.approx(4.0)
    assert not is_line(two_lines, WIND_X, 0.5)
    assert formation_error(two_lines, WIND_X, 0.5, link_m=3.0)["n_groups"] == 1


def test_bad_inputs_name_the_field():
    with pytest.raises(ConfigError) as e:
        formation_error(np.zeros((3, 3)), WIND_X, 0.5)
    assert e.value.field == "positions"
    with pytest.raises(ConfigError) as e:
        formation_error(np.array([[0.0, np.nan]]), WIND_X, 0.5)
    assert e.value.field == "positions"
    with pytest.raises(ConfigError) as e:
        formation_error(np.zeros((2, 2)), [0.0, 0.0], 0.5)
    assert e.value.field == "wind_dir"
    with pytest.raises(ConfigError) as e:
        formation_error(np.zeros((2, 2)), WIND_X, -1.0)
    assert e.value.field == "d1_m"


def test_one_robot():
    m = formation_error(np.array([[1.0, 2.0]]), WIND_X, 0.5)
    assert m["error"] == 0.0 and m["n_groups"] == 1


# ---------------------------------------------------------------- the "established" rule (docs/control.md)
def established(_metrics, pos, formation, d1):
    return formation_holds(pos, WIND_X, d1, formation)[0]


def test_established_defaults_as_documented():
    lim = EstablishLimits()
    assert (lim.hold_s, lim.spread_max_d1, lim.gap_max_rel_error, lim.nn_max_rel_error) == (2.0, 0.5, 0.3, 0.3)


def test_detector_needs_the_hold():
    d1 = 0.5
    line = np.array([[0.0, 0.0], [0.0, 0.5], [0.0, 1.0]])
    det = EstablishmentDetector("line", d1, WIND_X)
    assert det.update(0.0, line) is None and det.update(1.5, line) is None
    assert det.update(2.0, line) == 2.0
    det = EstablishmentDetector("line", d1, WIND_X, EstablishLimits(hold_s=0.0))
    assert det.update(0.5, line) == 0.5


@pytest.mark.parametrize(
    "gap, spread, ok",
    [
        (1.00, 0.00, True),
        (1.25, 0.00, True),  # gaps 25 % off: within LINE_GAP = 30 %
        (1.35, 0.00, False),
        (1.00, 0.45, True),  # spread 0.45 D1: within LINE_SPREAD = 0.5 D1
        (1.00, 0.55, False),
    ],
)
def test_line_established_rule(gap, spread, ok):
    d1 = 0.5
    pos = np.array([[0.0, 0.0], [spread * d1, gap * d1], [0.0, 2 * gap * d1]])
    m = formation_error(pos, WIND_X, d1)
    assert established(m, pos, "line", d1) is ok


def test_hyperball_established_rule():
    d1 = 0.5
    tri = d1 * np.array([[0.0, 0.0], [1.0, 0.0], [0.5, math.sqrt(3) / 2]])
    assert established(formation_error(tri, WIND_X, d1), tri, "hyperball", d1)
    # the line rule rejects the triangle: spread 0.87 D1 > 0.5 D1
    assert not established(formation_error(tri, WIND_X, d1), tri, "line", d1)
    far = tri.copy()
    far[2] += [0.0, 0.4 * d1]  # robot 2's nearest neighbour now ~1.3 D1 away
    assert not established(formation_error(far, WIND_X, d1), far, "hyperball", d1)
    one = np.array([[0.0, 0.0]])
    assert established(formation_error(one, WIND_X, d1), one, "line", d1)
