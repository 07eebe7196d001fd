import json

import numpy as np
import pytest

from swarmd.errors import ConfigError
from swarmd.law import LAW_SCHEMA, SpacingLaw
from swarmd.science.fitlaw import FITTED_LAW_PATH, dependence_summary, fit_law, law_form


def _records(a, b, c, d, winds, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for st in ("A-B", "E-F"):
        for n in (3, 9):
            for u in winds:
                out.append({"wind_mps": u, "stability": st, "sensors": n,
                            "spacing_m": float(law_form(u, a, b, c, d) + rng.normal(0, noise))})
    return out


def test_fit_recovers_known_coefficients(tmp_path):
    winds = list(np.geomspace(0.1, 15, 20))
    law = fit_law(_records(2.0, 1.5, -0.02, 0.5, winds))
    assert (law.a, law.b, law.c, law.d) == pytest.approx((2.0, 1.5, -0.02, 0.5), abs=1e-5)
    assert law.mse_m2 < 1e-12
    path = tmp_path / "law.json"
    law.save(path)
    assert json.loads(path.read_text())["schema"] == LAW_SCHEMA
    again = SpacingLaw.load(path)
    assert again.d1(1.0) == pytest.approx(law.d1(1.0))


def test_fit_reports_mse_of_noisy_points():
    winds = list(np.geomspace(0.1, 15, 20))
    law = fit_law(_records(2.0, 1.5, -0.02, 0.5, winds, noise=0.05))
    assert 1e-5 < law.mse_m2 < 0.01
    assert law.meta["mse_all_optima_m2"] > law.mse_m2  # individual optima scatter more than the means


def test_fit_needs_four_winds():
    with pytest.raises(ConfigError, match="winds"):
        fit_law(_records(2.0, 1.5, -0.02, 0.5, [0.5, 1.0, 2.0]))


def test_dependence_summary():
    recs = [{"wind_mps": 1.0, "stability": s, "sensors": n, "spacing_m": sp}
            for s, n, sp in (("A-B", 3, 1.0), ("A-B", 9, 0.8), ("E-F", 3, 1.1), ("E-F", 9, 0.7))]
    (row,) = dependence_summary(recs)
    assert row["mean_spacing_m"] == pytest.approx(0.9)
    assert row["spread_over_n_m"] == pytest.approx(0.4)
    assert row["spread_over_class_m"] == pytest.approx(0.1)


def test_shipped_fitted_law_loads():
    law = SpacingLaw.load(FITTED_LAW_PATH)
    assert law.wind_min_mps == pytest.approx(0.1)
    assert law.wind_max_mps == pytest.approx(15.0)
    assert law.meta["n_optima"] >= 14 * 20 * 4
    assert law.d1(0.2) > law.d1(2.0) > 0
