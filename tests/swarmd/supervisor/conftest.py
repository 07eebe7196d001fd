import textwrap

import pytest

SMALL_SPEC = """
name = "small"
master_seed = 7
repetitions = 3

[arena]
width_m = 12
height_m = 10

[source]
xy = [1.5, 5.0]
release_gps = 0.01

[wind]
speeds_mps = [1.0]
stability = "E-F"

[plume]
models = ["gaussian"]

[swarm]
robots = [3]
formations = ["line", "hyperball"]
d1_m = [0.6, "law"]
release_region = { xmin = 4.0, xmax = 5.5, ymin = 4.0, ymax = 6.0 }

[trial]
time_limit_s = 20
max_formation_s = 120
"""


@pytest.fixture
def small_spec_text() -> str:
    return textwrap.dedent(SMALL_SPEC)


@pytest.fixture
def small_spec_path(tmp_path, small_spec_text):
    p = tmp_path / "small.toml"
    p.write_text(small_spec_text)
    return p
