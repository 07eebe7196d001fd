import math

import numpy as np
import pytest

from swarmd.errors import ConfigError
from swarmd.science.coverage import CoverageModel
from swarmd.science.formation import crosswind_line


def test_two_coincident_sensors_equal_one_sensor_with_their_combined_probability(small_model):
    """Eq 3 makes two sensors at one spot detect with 1 - (1 - P)^2, so they cover exactly what
    one sensor covers at the threshold 1 - sqrt(1 - S_th), which is more than one sensor at S_th."""
    m = small_model
    spot = [[18.05, 10.05]]
    two = m.coverage_cells(spot * 2)
    one = m.coverage_cells(spot)
    s_equiv = 1 - math.sqrt(1 - m.s_th)
    one_equiv = CoverageModel(m.wind_mps, m.stability, m.k, m.q_gps, s_equiv, m.cell_m, m.region_m).coverage_cells(spot)
    assert two == one_equiv
    assert two > one > 0
    # Coincident sensors are never as good as the same two sensors side by side.
    assert m.coverage_cells([[18.05, 9.45], [18.05, 10.65]]) > two


def test_coverage_grows_with_n(small_model):
    areas = [small_model.coverage_m2(crosswind_line(n, 0.8, small_model.region_m)) for n in range(1, 8)]
    assert all(b > a for a, b in zip(areas, areas[1:])), areas


def test_crosswind_line_beats_alongwind_line(small_model):
    m = small_model
    for n, d in ((3, 0.8), (5, 1.1)):
        cross = [[19.95, 10.0 + (i - (n - 1) / 2) * d] for i in range(n)]
        along = [[19.95 - i * d, 10.05] for i in range(n)]
        assert m.coverage_cells(cross) > m.coverage_cells(along)


@pytest.mark.parametrize("wind,stability,k,wind_dir_deg", [
    (1.0, "E-F", 45.0, 0.0), (0.3, "A-B", 45.0, 0.0), (4.0, "C", 100.0, 30.0),
    (2.0, "D", 45.0, 135.0), (1.0, "E-F", 1e5, 0.0),
])
def test_fast_evaluator_equals_direct_eq3(wind, stability, k, wind_dir_deg):
    m = CoverageModel(wind, stability, k=k, cell_m=0.1, region_m=(20.0, 15.0), wind_dir_rad=math.radians(wind_dir_deg))
    rng = np.random.default_rng(7)
    for n in (1, 3, 8):
        pos = rng.uniform([0, 0], [20.0, 15.0], (n, 2))
        fast = m.coverage_cells(pos)
        direct = m.direct_coverage_cells(pos)
        assert fast == direct
        np.testing.assert_allclose(m.probability_map(pos), m.direct_probability_map(pos), atol=1e-9)


def test_only_k_q_over_u_matters(small_model):
    m = small_model
    pos = crosswind_line(4, 0.9, m.region_m)
    twice = CoverageModel(2 * m.wind_mps, m.stability, 2 * m.k, m.q_gps, m.s_th, m.cell_m, m.region_m)
    assert twice.coverage_cells(pos) == m.coverage_cells(pos)


def test_wind_direction_rotates_the_footprint():
    """Wind along +y with positions rotated 90 deg about the centre covers the same cells."""
    east = CoverageModel(1.0, "D", cell_m=0.1, region_m=(20.0, 20.0))
    north = CoverageModel(1.0, "D", cell_m=0.1, region_m=(20.0, 20.0), wind_dir_rad=math.pi / 2)
    pos = np.array([[19.05, 8.35], [18.45, 11.25], [15.05, 10.05]])
    rot = np.column_stack([20.0 - pos[:, 1], pos[:, 0]])
    assert east.coverage_cells(pos) == north.coverage_cells(rot) > 0
    mask_e, mask_n = east.covered_mask(pos), north.covered_mask(rot)
    np.testing.assert_array_equal(np.rot90(mask_e), mask_n)


def test_coverage_lies_upwind_of_the_sensor(small_model):
    mask = small_model.covered_mask([[12.05, 10.05]])
    ix, iy = np.nonzero(mask)
    assert ix.max() <= 120  # no covered cell downwind of the sensor's cell (index 120)
    assert ix.min() < 100


def test_bad_model_parameters_name_the_field():
    with pytest.raises(ConfigError, match="wind_mps=0"):
        CoverageModel(0.0)
    with pytest.raises(ConfigError, match="cell_m=0.3"):
        CoverageModel(1.0, cell_m=0.3, region_m=(50.0, 50.0))
    with pytest.raises(ConfigError, match="s_th"):
        CoverageModel(1.0, s_th=1.5)
    with pytest.raises(ConfigError, match="stability='X'"):
        CoverageModel(1.0, stability="X")
    m = CoverageModel(1.0, cell_m=0.5, region_m=(10.0, 10.0))
    with pytest.raises(ConfigError, match=r"positions\[1\]"):
        m.coverage_cells([[1.0, 1.0], [11.0, 2.0]])
    with pytest.raises(ConfigError, match="positions"):
        m.coverage_cells([1.0, 2.0, 3.0])
