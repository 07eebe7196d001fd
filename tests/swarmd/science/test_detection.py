import math

import numpy as np
import pytest

from swarmd.science.detection import combined_probability, detection_probability
from swarmd.science.dispersion import sigma_y_m, sigma_z_m


def test_eq2_as_written_with_q_in_grams_per_second():
    k, q, u, x, y = 45.0, 0.01, 2.0, 5.0, 0.3
    sy, sz = sigma_y_m(x, "C"), sigma_z_m(x, "C")
    expected = k * q / (2 * math.pi * u * sy * sz) * math.exp(-(y**2) / (2 * sy**2))
    assert 0 < expected < 1
    assert detection_probability(x, y, u, "C", k, q) == pytest.approx(expected, rel=1e-12)


def test_eq2_symmetric_cross_wind():
    y = np.linspace(0, 3, 31)
    for st in ("A-B", "E-F"):
        left = detection_probability(4.0, -y, 0.5, st, 100.0, 0.01)
        right = detection_probability(4.0, y, 0.5, st, 100.0, 0.01)
        np.testing.assert_array_equal(left, right)
        assert np.all(np.diff(right) <= 0)  # falls off away from the plume axis


def test_eq2_zero_when_source_not_upwind():
    x = np.array([-10.0, -0.1, 0.0])
    np.testing.assert_array_equal(detection_probability(x, 0.0, 1.0, "E-F", 1e5, 0.01), 0.0)


def test_eq2_clipped_to_one_near_the_sensor():
    # Taken literally (k = 1e5) the formula exceeds 1 over most of a 50 m region; it is clipped.
    p = detection_probability(np.array([1e-6, 0.1, 10.0, 40.0]), 0.0, 1.0, "E-F", 1e5, 0.01)
    np.testing.assert_array_equal(p, 1.0)
    # Tiny x: the peak overflows and the Gaussian underflows; no NaN, just 0 off axis.
    assert detection_probability(1e-9, 1.0, 1.0, "E-F", 1e5, 0.01) == 0.0


def test_eq3_combined_probability():
    p = np.array([0.2, 0.5, 0.0])
    assert combined_probability(p) == pytest.approx(1 - 0.8 * 0.5)
    assert combined_probability(np.array([1.0, 0.3])) == 1.0
    grid = np.random.default_rng(0).uniform(0, 1, (4, 10, 10))
    out = combined_probability(grid, axis=0)
    assert out.shape == (10, 10)
    assert np.all(out >= grid.max(axis=0) - 1e-15)
