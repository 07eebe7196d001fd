import json

import pytest

from sim.config import URG_BEAMS, WorldConfig
from swarmd.errors import ConfigError
from swarmd.science.coverage import DEFAULT_K_M3PG, DEFAULT_S_TH


def _field(bad: dict) -> str:
    with pytest.raises(ConfigError) as info:
        WorldConfig.model_validate(bad)
    return info.value.field


def test_defaults_are_the_papers_arena():
    c = WorldConfig.model_validate({})
    assert (c.arena.width_m, c.arena.height_m) == (30.0, 40.0)
    assert c.plume.source_xy == (3.0, 20.0)
    assert c.wind.speed_mps == 1.0 and c.wind.direction_rad == 0.0
    assert c.robot.radius_m == 0.1 and c.robot.v_max_mps == 0.1 and c.robot.omega_max_rps == 1.0
    assert c.dt == 0.1 and c.laser.beams == URG_BEAMS == 683
    assert c.plume.k == DEFAULT_K_M3PG
    assert c.gas_threshold() == pytest.approx(DEFAULT_S_TH / DEFAULT_K_M3PG)


@pytest.mark.parametrize(
    "bad, field",
    [
        ({"plume": {"stability": "Z"}}, "plume.stability"),
        ({"plume": {"model": "smoke"}}, "plume.model"),
        ({"plume": {"model": "file"}}, "plume.path"),
        ({"plume": {"k": 0}}, "plume.k"),
        ({"robot": {"radius_m": -0.1}}, "robot.radius_m"),
        ({"laser": {"range_min_m": 9.0}}, "laser.range_min_m"),
        ({"arena": {"obstacles": [[[0, 0], [1, 1]]]}}, "arena.obstacles"),
        ({"wind": {"direction_rad": float("nan")}}, "wind.direction_rad"),
        ({"dt": "fast"}, "dt"),
        ({"colour": "red"}, "colour"),
    ],
)
def test_bad_fields_are_named(bad, field):
    assert _field(bad) == field


def test_error_message_names_field_and_value():
    with pytest.raises(ConfigError, match=r"plume.stability='Z'"):
        WorldConfig.model_validate({"plume": {"stability": "Z"}})


def test_stability_aliases():
    assert WorldConfig.model_validate({"plume": {"stability": "ef"}}).plume.stability == "E-F"


def test_from_file_toml_and_json(tmp_path):
    t = tmp_path / "w.toml"
    t.write_text('dt = 0.05\n[wind]\nspeed_mps = 2.5\n[plume]\nmodel = "filament"\n')
    c = WorldConfig.from_file(t)
    assert c.dt == 0.05 and c.wind.speed_mps == 2.5 and c.plume.model == "filament"
    j = tmp_path / "w.json"
    j.write_text(json.dumps({"robot": {"radius_m": 0.17}}))
    assert WorldConfig.from_file(j).robot.radius_m == 0.17


def test_from_file_errors(tmp_path):
    with pytest.raises(ConfigError) as info:
        WorldConfig.from_file(tmp_path / "missing.toml")
    assert info.value.field == "world.path"
    bad = tmp_path / "w.yaml"
    bad.write_text("dt: 1")
    with pytest.raises(ConfigError, match="toml or .json"):
        WorldConfig.from_file(bad)
    broken = tmp_path / "w.toml"
    broken.write_text("dt = = 1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        WorldConfig.from_file(broken)
    nested = tmp_path / "n.toml"
    nested.write_text("[gas]\ntau_s = -1\n")
    with pytest.raises(ConfigError) as info:
        WorldConfig.from_file(nested)
    assert info.value.field == "gas.tau_s"


def test_from_file_finds_frames_next_to_it(tmp_path, monkeypatch):
    import numpy as np

    from sim.plumes.frames import write_frames
    from sim.world import World

    d = tmp_path / "exp"
    d.mkdir()
    write_frames(d / "fluent.npz", [0.0], [0.0, 30.0], [0.0, 40.0], np.ones((1, 2, 2)))
    (d / "world.toml").write_text('[plume]\nmodel = "file"\npath = "fluent.npz"\n')
    monkeypatch.chdir(tmp_path)
    c = WorldConfig.from_file(d / "world.toml")
    assert c.plume.path == str(d / "fluent.npz")
    assert World(c, seed=0).plume.concentration(np.array([[10.0, 10.0]]))[0] == 1.0


@pytest.mark.parametrize("make, reason", [
    (lambda p: p.symlink_to("/dev/zero"), "is a character device, not a regular file"),
    (lambda p: p.mkdir(), "is a directory, not a file"),
    (lambda p: p.write_bytes(b'dt = 0.1\n# \xff\n'), "is not UTF-8 text (invalid byte at offset 11)"),
    (lambda p: p.write_text("#" * (5 * 1024 * 1024)), "more than the 4.0 MiB allowed"),
])
def test_world_file_that_cannot_be_a_world(tmp_path, make, reason):
    p = tmp_path / "world.toml"
    make(p)
    with pytest.raises(ConfigError) as info:
        WorldConfig.from_file(p)
    assert (info.value.field, info.value.value) == ("world.path", str(p))
    assert reason in info.value.reason


@pytest.mark.parametrize("text, field", [
    ("[plume]\nrelease_gps = 1e999\n", "plume.release_gps"),  # TOML reads 1e999 as inf
    ("[wind]\nspeed_mps = inf\n", "wind.speed_mps"),
    ("[laser]\nbeams = 5000\n", "laser.beams"),  # above the lockstep wire's MAX_BEAMS
    ("[arena]\nobstacles = [[[0, 0], [1, nan], [1, 1]]]\n", "arena.obstacles"),
])
def test_world_limits_and_non_finite_numbers(tmp_path, text, field):
    p = tmp_path / "world.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as info:
        WorldConfig.from_file(p)
    assert info.value.field.startswith(field), str(info.value)
