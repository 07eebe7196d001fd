"""Shared fixtures: small coverage models keep the science tests fast."""

import pytest

from swarmd.science.coverage import CoverageModel


@pytest.fixture
def small_model():
    """E-F, 1 m/s, default k, on a 20 x 20 m region with 0.1 m cells."""
    return CoverageModel(1.0, "E-F", cell_m=0.1, region_m=(20.0, 20.0))
