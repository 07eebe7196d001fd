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


# ---------------------------------------------------------------- PyYAML, every field, the limits

def test_yaml_forms_map_server_writes_are_read(tmp_path):
    # block list, quoted image name, comments, 1e-2 without a dot (yaml-cpp reads it as a number)
    text = ("# a map\nimage: 'm.pgm'   # quoted\nresolution: 1e-1\norigin:\n  - 1.0\n  - 2.0\n  - 0.0\n"
            "negate: false\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n")
    g = load_map(_write_map(tmp_path, text))
    assert g.resolution == pytest.approx(0.1) and g.origin == (1.0, 2.0) and g.occupied.shape == (4, 5)


@pytest.mark.parametrize(
    "text, field, value",
    [
        (GOOD.replace("resolution: 0.1", "resolution: .nan"), "map.resolution", None),
        (GOOD.replace("resolution: 0.1", "resolution: '0.1'"), "map.resolution", "0.1"),
        (GOOD.replace("resolution: 0.1", "resolution: [0.1]"), "map.resolution", [0.1]),
        (GOOD.replace("origin: [1.0, 2.0, 0.0]", "origin: [1.0, true, 0.0]"), "map.origin", [1.0, True, 0.0]),
        (GOOD.replace("origin: [1.0, 2.0, 0.0]", "origin: [1.0, .inf, 0.0]"), "map.origin", None),
        (GOOD.replace("origin: [1.0, 2.0, 0.0]", "origin: [1.0, 2.0, 0.5]"), "map.origin", [1.0, 2.0, 0.5]),
        (GOOD.replace("origin: [1.0, 2.0, 0.0]", "origin: {x: 1}"), "map.origin", {"x": 1}),
        (GOOD.replace("negate: 0", "negate: 0.5"), "map.negate", 0.5),
        (GOOD.replace("negate: 0", "negate: maybe"), "map.negate", "maybe"),
        (GOOD.replace("occupied_thresh: 0.65", "occupied_thresh: 1.5"), "map.occupied_thresh", 1.5),
        (GOOD.replace("free_thresh: 0.196", "free_thresh: high"), "map.free_thresh", "high"),
        (GOOD + "mode: fancy\n", "map.mode", "fancy"),
        (GOOD.replace("image: m.pgm", "image: 42"), "map.image", 42),
        (GOOD.replace("image: m.pgm", "image: ''"), "map.image", ""),
        (GOOD + "resolution: 0.2\n", "map.resolution", None),  # a duplicate key
    ],
)
def test_every_field_is_checked(tmp_path, text, field, value):
    with pytest.raises(ConfigError) as info:
        load_map(_write_map(tmp_path, text))
    assert info.value.field == field, str(info.value)
    if value is not None:
        assert info.value.value == value
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("text, reason", [
    ("image: [unclosed\n", "not valid YAML"),
    ("- image: m.pgm\n", "a map_server YAML is a mapping"),
    ("just a line\n", "a map_server YAML is a mapping"),
    ("", "a map_server YAML is a mapping"),
])
def test_broken_yaml_is_one_line(tmp_path, text, reason):
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(ConfigError) as info:
        load_map(tmp_path / "m.yaml")
    assert info.value.field == "arena.map" and reason in info.value.reason
    assert "\n" not in str(info.value)


def test_map_yaml_that_is_not_a_file(tmp_path):
    for target, reason in (("/dev/zero", "is a character device"), (str(tmp_path), "is a directory")):
        link = tmp_path / "link.yaml"
        if link.is_symlink():
            link.unlink()
        link.symlink_to(target)
        with pytest.raises(ConfigError) as info:
            load_map(link)
        assert info.value.field == "arena.map" and reason in info.value.reason


def test_image_that_never_ends_or_is_a_fifo(tmp_path):
    import os

    (tmp_path / "m.yaml").write_text(GOOD.replace("image: m.pgm", "image: /dev/zero"))
    with pytest.raises(ConfigError) as info:
        load_map(tmp_path / "m.yaml")
    assert (info.value.field, info.value.value) == ("map.image", "/dev/zero")
    assert "character device" in info.value.reason
    os.mkfifo(tmp_path / "fifo.pgm")
    (tmp_path / "m.yaml").write_text(GOOD.replace("image: m.pgm", "image: fifo.pgm"))
    with pytest.raises(ConfigError) as info:
        load_map(tmp_path / "m.yaml")
    assert info.value.field == "map.image" and "FIFO" in info.value.reason


def test_huge_image_is_refused_from_its_header(tmp_path):
    # 100000 x 100000 cells: refused from the header, no pixel is read or allocated
    (tmp_path / "m.pgm").write_bytes(b"P5\n100000 100000\n255\n" + bytes(100))
    (tmp_path / "m.yaml").write_text(GOOD)
    with pytest.raises(ConfigError) as info:
        load_map(tmp_path / "m.yaml")
    assert (info.value.field, info.value.value) == ("map.image.cells", "100000x100000")
    assert "more than the 4194304 allowed" in info.value.reason
    (tmp_path / "m.pgm").write_bytes(b"P5\n" + b"9" * 40 + b" 4\n255\n")
    with pytest.raises(ConfigError) as info:
        load_map(tmp_path / "m.yaml")
    assert info.value.field == "map.image.width"


def test_noise_like_image_is_refused_by_its_obstacle_edges(tmp_path):
    from sim.mapfile import MAX_MAP_SEGMENTS

    rng = np.random.default_rng(3)
    img = np.where(rng.random((600, 600)) < 0.5, 0, 254).astype(np.uint8)
    with pytest.raises(ConfigError) as info:
        load_map(_write_map(tmp_path, GOOD, img))
    assert info.value.field == "map.image" and f"more than the {MAX_MAP_SEGMENTS}" in info.value.reason
    # a checkerboard merges into long straight runs: allowed (the world's release is not this module's)
    board = np.where(np.indices((300, 300)).sum(0) % 2, 0, 254).astype(np.uint8)
    assert load_map(_write_map(tmp_path, GOOD, board)).occupied.shape == (300, 300)


def test_segment_count_matches_the_segments_made():
    from sim.mapfile import OccupancyGrid

    rng = np.random.default_rng(5)
    for shape in ((1, 1), (7, 3), (40, 50)):
        g = OccupancyGrid(rng.random(shape) < 0.4, 0.1, (0.0, 0.0))
        assert g.segment_count() == len(g.boundary_segments())


@pytest.mark.parametrize("data, field", [
    (b"P6\n2 2\n255\n" + bytes(12), "map.image.magic"),
    (b"P5\n2 2\n70000\n" + bytes(8), "map.image.maxval"),
    (b"P2\n2 2\n255\n1 2 3 -4\n", "map.image.pixels"),
    (b"P2\n2 2\n255\n1 2 3 400\n", "map.image.pixels"),
    (b"P2\n2 2\n255\n1 2 3\n", "map.image.pixels"),
    (b"P5\n2 2", "map.image.maxval"),
])
def test_malformed_pgm(tmp_path, data, field):
    (tmp_path / "m.pgm").write_bytes(data)
    (tmp_path / "m.yaml").write_text(GOOD)
    with pytest.raises(ConfigError) as info:
        load_map(tmp_path / "m.yaml")
    assert info.value.field == field, str(info.value)


def test_raw_mode_uses_the_pixel_as_percent(tmp_path):
    img = np.array([[0, 100], [50, 70]], dtype=np.uint16)
    write_pgm(tmp_path / "m.pgm", img, binary=False, maxval=100)
    text = GOOD.replace("occupied_thresh: 0.65", "occupied_thresh: 0.6") + "mode: raw\n"
    (tmp_path / "m.yaml").write_text(text)
    g = load_map(tmp_path / "m.yaml", unknown_is_occupied=False)
    assert g.occupied[::-1].tolist() == [[False, True], [False, True]]
