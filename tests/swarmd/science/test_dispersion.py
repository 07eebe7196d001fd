import math

import numpy as np
import pytest

from swarmd.errors import ConfigError
from swarmd.science.dispersion import (STABILITY_CLASSES, mean_concentration_gpm3, parse_stability, sigma_y_m,
                                       sigma_z_m)

# Table 1 of the paper evaluated by hand at x = 10, 100, 1000 m: (sigma_y, sigma_z) in m.
TABLE_1_VALUES = {
    "A-B": {10: (3.1936, 2.4120), 100: (31.3786, 25.1714), 1000: (270.4494, 339.4113)},
    "C": {10: (2.1956, 2.0), 100: (21.5728, 20.0), 1000: (185.9339, 200.0)},
    "D": {10: (1.5968, 1.3979), 100: (15.6893, 13.7946), 1000: (135.2247, 122.7881)},
    "E-F": {10: (1.0978, 0.7941), 100: (10.7864, 7.4600), 1000: (92.9670, 50.5964)},
}


@pytest.mark.parametrize("stability", STABILITY_CLASSES)
def test_sigmas_match_table_1(stability):
    for x, (sy, sz) in TABLE_1_VALUES[stability].items():
        assert sigma_y_m(x, stability) == pytest.approx(sy, abs=1e-4)
        assert sigma_z_m(x, stability) == pytest.approx(sz, abs=1e-4)


def test_sigmas_vectorised_and_order_of_classes():
    x = np.array([1.0, 50.0, 500.0])
    sy = [sigma_y_m(x, s) for s in STABILITY_CLASSES]
    # The plume narrows from neutral (A-B) to strong inversion (E-F) at every distance.
    for wider, narrower in zip(sy, sy[1:]):
        assert np.all(wider > narrower)


def test_stability_aliases_and_unknown_class():
    assert parse_stability("ef") == "E-F"
    assert parse_stability(" a-b ") == "A-B"
    with pytest.raises(ConfigError) as exc:
        parse_stability("G")
    assert "stability='G'" in str(exc.value)


def test_eq1_peak_and_zero_upwind():
    q, u = 0.01, 1.0
    x = 10.0
    sy, sz = sigma_y_m(x, "D"), sigma_z_m(x, "D")
    expected = q / (2 * math.pi * u * sy * sz)
    assert mean_concentration_gpm3(x, 0.0, 0.0, q, u, "D") == pytest.approx(expected)
    assert mean_concentration_gpm3(-x, 0.0, 0.0, q, u, "D") == 0.0
    assert mean_concentration_gpm3(0.0, 0.0, 0.0, q, u, "D") == 0.0
    # Gaussian cross-wind and vertical profiles.
    ratio = mean_concentration_gpm3(x, sy, 0.0, q, u, "D") / expected
    assert ratio == pytest.approx(math.exp(-0.5))
    ratio = mean_concentration_gpm3(x, 0.0, sz, q, u, "D") / expected
    assert ratio == pytest.approx(math.exp(-0.5))


def test_eq1_rejects_bad_wind():
    with pytest.raises(ConfigError):
        mean_concentration_gpm3(1.0, 0.0, 0.0, 0.01, 0.0, "D")
