import math

import numpy as np
import pytest

from sim.arena import EXAMPLE_MAP, load_map, read_pgm_with_maxval, write_pgm
from sim.world import World
from swarmd.errors import ConfigError


def test_example_map_loads_with_its_features():
    g = load_map(EXAMPLE_MAP)
    assert g.occupied.shape == (120, 160) and g.resolution == 0.05 and g.origin == (0.0, 0.0)
    pts = np.array([[4.5, 2.3], [2.1, 4.1], [7.5, 5.5], [1.0, 1.0], [0.05, 3.0], [3.0, 3.0]])
    # table, pillar, unknown corner (occupied by default), free floor, wall, free floor
    assert g.occupied_at(pts).tolist() == [True, True, True, False, True, False]
    free_unknown = load_map("lab.yaml", unknown_is_occupied=False)  # found in sim/maps/
    assert not free_unknown.occupied_at(np.array([[7.5, 5.5]]))[0]


def test_laser_sees_the_table_in_the_map():
    w = World({"arena": {"width_m": 8.0, "height_m": 6.0, "map": "lab.yaml"},
               "plume": {"source_xy": [1.0, 3.0]}}, seed=0)
    w.add_robot("a", (3.0, 2.3, 0.0))  # table's west face at x = 4.0
    obs = w.observe("a")
    r = obs.ranges[np.argmin(np.abs(obs.range_angles))]
    assert r == pytest.approx(1.0, abs=1e-9)
    r_back = obs.ranges[np.argmin(np.abs(obs.range_angles - math.radians(110)))]
    assert np.isfinite(r_back)
    with pytest.raises(ConfigError):
        w.add_robot("b", (4.5, 2.3, 0.0))


def test_pgm_round_trip_p2_and_p5(tmp_path):
    img = np.arange(12, dtype=np.uint8).reshape(3, 4) * 20
    for binary in (True, False):
        p = tmp_path / f"m{binary}.pgm"
        write_pgm(p, img, binary=binary)
        back, maxval = read_pgm_with_maxval(p)
        assert maxval == 255 and (back == img).all()


def _write_map(tmp_path, yaml_text, img=None):
    img = np.full((4, 5), 254, dtype=np.uint8) if img is None else img
    write_pgm(tmp_path / "m.pgm", img)
    (tmp_path / "m.yaml").write_text(yaml_text)
    return tmp_path / "m.yaml"


GOOD = "image: m.pgm\nresolution: 0.1\norigin: [1.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"


def test_map_orientation_row0_is_top(tmp_path):
    img = np.full((4, 5), 254, dtype=np.uint8)
    img[0, 0] = 0  # top-left pixel -> highest row, lowest x
    g = load_map(_write_map(tmp_path, GOOD, img))
    assert g.occupied_at(np.array([[1.05, 2.35]]))[0]
    assert not g.occupied_at(np.array([[1.05, 2.05]]))[0]


@pytest.mark.parametrize(
    "text, field",
    [
        (GOOD.replace("resolution: 0.1", "resolution: -1"), "map.resolution"),
        (GOOD.replace("origin: [1.0, 2.0, 0.0]", "origin: [1.0, 2.0]"), "map.origin"),
        (GOOD.replace("free_thresh: 0.196", "free_thresh: 0.9"), "map.free_thresh"),
        (GOOD.replace("image: m.pgm", "image: nothere.pgm"), "map.image"),
        (GOOD + "colour: blue\n", "map.colour"),
        (GOOD.replace("resolution: 0.1\n", ""), "map.resolution"),
    ],
)
def test_bad_map_fields_named(tmp_path, text, field):
    with pytest.raises(ConfigError) as info:
        load_map(_write_map(tmp_path, text))
    assert info.value.field == field


def test_truncated_pgm(tmp_path):
    (tmp_path / "m.pgm").write_bytes(b"P5\n5 4\n255\n" + bytes(7))
    (tmp_path / "m.yaml").write_text(GOOD)
    with pytest.raises(ConfigError) as info:
        load_map(tmp_path / "m.yaml")
    assert info.value.field == "map.image.pixels"
