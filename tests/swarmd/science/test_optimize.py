import numpy as np
import pytest

from swarmd.errors import ConfigError
from swarmd.science.coverage import CoverageModel
from swarmd.science.formation import crosswind_line
from swarmd.science.optimize import optimize_free, optimize_line


def test_single_sensor_sits_at_the_downwind_edge(small_model):
    r = optimize_line(small_model, 1)
    assert r.positions.shape == (1, 2)
    assert r.positions[0, 0] == pytest.approx(19.95)
    assert r.coverage_m2 == pytest.approx(small_model.coverage_m2(r.positions))


def test_line_optimum_beats_other_spacings(small_model):
    m = small_model
    r = optimize_line(m, 4)
    st = r.stats
    assert st["downwind_spread_m"] == 0.0
    assert st["spacing_std_m"] <= m.cell_m  # equal spacing up to the cell snapping
    assert abs(st["spacing_mean_m"] - r.line_spacing_m) <= m.cell_m
    for factor in (0.3, 0.6, 0.85, 1.2, 1.6, 2.5):
        other = m.coverage_m2(crosswind_line(4, r.line_spacing_m * factor, m.region_m))
        assert other <= r.coverage_m2 + 1e-9


def test_line_spacing_shrinks_with_wind():
    spacings = [optimize_line(CoverageModel(u, "D", region_m=(20.0, 20.0)), 5).line_spacing_m for u in (0.5, 2.0, 8.0)]
    assert spacings[0] > spacings[1] > spacings[2] > 0


def test_global_search_never_loses_to_the_line_and_is_reproducible(small_model):
    line = optimize_line(small_model, 3)
    a = optimize_free(small_model, 3, method="global", starts=2, seed=3)
    b = optimize_free(small_model, 3, method="global", starts=2, seed=3)
    assert a.coverage_m2 >= line.coverage_m2
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.coverage_m2 == pytest.approx(small_model.coverage_m2(a.positions))
    assert small_model.direct_coverage_cells(a.positions) * small_model.cell_area_m2 == pytest.approx(a.coverage_m2)
    assert np.all((a.positions >= 0) & (a.positions <= 20.0))


def test_powell_as_in_the_paper(small_model):
    r = optimize_free(small_model, 3, method="powell", seed=1)
    assert r.method == "powell"
    assert r.evaluations > 10
    assert np.all((r.positions >= 0) & (r.positions <= 20.0))
    assert r.coverage_m2 == pytest.approx(small_model.coverage_m2(r.positions))
    out = r.to_json()
    for key in ("positions", "coverage_m2", "spacing_mean_m", "spacing_std_m", "downwind_spread_m",
                "evaluations", "seconds"):
        assert key in out


def test_bad_arguments(small_model):
    with pytest.raises(ConfigError, match="sensors=0"):
        optimize_line(small_model, 0)
    with pytest.raises(ConfigError, match="method='annealing'"):
        optimize_free(small_model, 2, method="annealing")
    with pytest.raises(ConfigError, match="sensors=2.5"):
        optimize_free(small_model, 2.5)
