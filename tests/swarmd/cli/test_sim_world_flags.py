"""`swarm sim` means what its world file and flags say: a flag given explicitly overrides the file,
a flag not given leaves the file alone; the default release region and the plot axes follow the
wind; directions are radians everywhere (or carry their unit). Run on the batch engine (fast),
with the engine recorded in summary.json."""

import json
import math

import pytest

from sim.config import WorldConfig
from sim.render import axis_labels
from sim.trial import release_region
from swarmd.cli.args import direction
from swarmd.cli.main import main
from swarmd.errors import ConfigError


def _sim(tmp_path, *argv):
    out = tmp_path / "out"
    rc = main(["sim", "--engine", "batch", "--robots", "3", "--seconds", "2", "--no-gif", "--quiet",
               "--out", str(out), *argv])
    assert rc == 0
    return json.loads((out / "summary.json").read_text())


def test_the_world_file_counts_unless_a_flag_is_given(tmp_path):
    world = tmp_path / "w.toml"
    world.write_text('[wind]\nspeed_mps = 2.0\ndirection_rad = 1.0\n[plume]\nmodel = "filament"\n')
    s = _sim(tmp_path, "--world", str(world))
    assert s["wind"] == {"speed_mps": 2.0, "direction_rad": 1.0} and s["plume"] == "filament"
    assert s["engine"] == "batch"
    s = _sim(tmp_path, "--world", str(world), "--wind", "3")
    assert s["wind"] == {"speed_mps": 3.0, "direction_rad": 1.0} and s["plume"] == "filament"
    s = _sim(tmp_path, "--world", str(world), "--plume", "gaussian", "--wind-dir", "90deg")
    assert s["wind"]["direction_rad"] == pytest.approx(math.pi / 2) and s["plume"] == "gaussian"
    s = _sim(tmp_path)  # no file: the flags' defaults
    assert s["wind"] == {"speed_mps": 5.0, "direction_rad": 0.0} and s["plume"] == "gaussian"


def test_laser_beams_flag(tmp_path):
    s = _sim(tmp_path, "--laser-beams", "32")
    assert s["robots"] == 3
    with pytest.raises(SystemExit):
        main(["sim", "--laser-beams", "0"])


@pytest.mark.parametrize("direction_rad", [0.0, math.pi / 2, math.pi, -math.pi / 2, 0.7])
def test_the_release_region_lies_downwind_of_the_source(direction_rad):
    cfg = WorldConfig.model_validate({"wind": {"direction_rad": direction_rad}, "plume": {"source_xy": [15.0, 20.0]}})
    xmin, xmax, ymin, ymax = release_region(cfg, 10)
    centre = ((xmin + xmax) / 2 - 15.0, (ymin + ymax) / 2 - 20.0)
    along = centre[0] * math.cos(direction_rad) + centre[1] * math.sin(direction_rad)
    across = -centre[0] * math.sin(direction_rad) + centre[1] * math.cos(direction_rad)
    assert along > 3.0 and abs(across) < 0.05 * along  # on the plume's axis, downwind
    assert 0 <= xmin < xmax <= 30 and 0 <= ymin < ymax <= 40


def test_a_run_with_the_wind_along_y_lines_up_across_it(tmp_path):
    s = _sim(tmp_path, "--wind-dir", str(math.pi / 2), "--wind", "1", "--seconds", "1")
    xs = [p[0] for p in s["final_poses"]]
    ys = [p[1] for p in s["final_poses"]]
    assert min(ys) > 20.0  # released downwind of the source at (3, 20): north of it
    assert max(xs) - min(xs) < 5.0


def test_plot_axes_follow_the_wind():
    assert axis_labels(0.0) == ("x (m), downwind", "y (m), cross-wind")
    assert axis_labels(math.pi / 2) == ("x (m), cross-wind", "y (m), downwind")
    assert "wind towards 40 deg" in axis_labels(math.radians(40))[1]


def test_directions_are_radians_or_say_their_unit():
    assert direction("--wind-dir", "1.5") == 1.5
    assert direction("--wind-dir", "1.5rad") == 1.5
    assert direction("--wind-dir", "90deg") == pytest.approx(math.pi / 2)
    for bad in ("north", "inf", ""):
        with pytest.raises(ConfigError) as e:
            direction("--wind-dir", bad)
        assert e.value.field == "--wind-dir"
    # `swarm optimize` takes the same unit: 90deg and pi/2 give the same result
    import subprocess
    import sys

    outs = [subprocess.run([sys.executable, "-m", "swarmd.cli", "optimize", "--sensors", "3", "--wind", "1",
                            "--wind-dir", d, "--json"], capture_output=True, text=True, timeout=120) for d in
            ("90deg", str(math.pi / 2))]
    assert outs[0].returncode == 0, outs[0].stderr
    assert json.loads(outs[0].stdout)["coverage_m2"] == json.loads(outs[1].stdout)["coverage_m2"]
