"""`swarm trials check` validates a spec as deep as a run needs: what would make every trial fail
later (control parameters, maps, plume files, world limits, non-finite numbers, the law) is one
line naming the field and the value, exit status 2, before anything runs."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest


def _trials_check(tmp_path, text: str):
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    r = subprocess.run([sys.executable, "-m", "swarmd.cli", "trials", "check", str(spec)],
                       capture_output=True, text=True, timeout=60)
    return r.returncode, r.stdout, r.stderr


def _refused(tmp_path, text: str, expected: str) -> str:
    rc, out, err = _trials_check(tmp_path, text)
    assert rc == 2, (rc, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("swarm trials: error: ") and expected in lines[0], lines[0]
    return lines[0]


def _with_swarm(spec: str, line: str) -> str:
    return spec.replace("release_region =", f"{line}\nrelease_region =")


def _with_arena(spec: str, line: str) -> str:
    return spec.replace("height_m = 10", f"height_m = 10\n{line}")


def test_the_small_spec_checks_ok(tmp_path, small_spec_text):
    rc, out, err = _trials_check(tmp_path, small_spec_text)
    assert rc == 0, err
    assert "4 configurations x 3 repetitions = 12 trials" in out


@pytest.mark.parametrize("extra, expected", [
    ("\n[world.laser]\nbeams = 5000\n",
     "world (gaussian/U1/N3/line/D1=0.6): laser.beams=5000: Input should be less than or equal to 4096"),
    ("\n[world.plume]\nrelease_gps = 1e999\n",
     "world (gaussian/U1/N3/line/D1=0.6): plume.release_gps=inf: Input should be a finite number"),
    ("\n[world.wind]\nmeander_tau_s = nan\n", "wind.meander_tau_s=nan: Input should be a finite number"),
])
def test_world_limits_and_non_finite_world_numbers(tmp_path, small_spec_text, extra, expected):
    _refused(tmp_path, small_spec_text + extra, expected)


def test_non_finite_spec_number(tmp_path, small_spec_text):
    _refused(tmp_path, small_spec_text.replace("release_gps = 0.01", "release_gps = 1e999"),
             "source.release_gps=inf: Input should be a finite number")


@pytest.mark.parametrize("control, expected", [
    ("control = { mu1 = -1 }", "swarm.control.mu1=-1: Input should be greater than 0"),
    ("control = { mu1 = 1e999 }", "swarm.control.mu1=inf: Input should be a finite number"),
    ("control = { gain = 2 }", "swarm.control.gain=2: unknown field"),
    ("control = { delta_d_m = 0.5, delta_d_factor = 1.2 }",
     "swarm.control.delta_d_m=0.5: need D2 < Delta_d, but D1=2.329 m (law 'eq9'"),
])
def test_control_parameters_as_the_agents_check_them(tmp_path, small_spec_text, control, expected):
    _refused(tmp_path, _with_swarm(small_spec_text, control), expected)


def test_the_law_file(tmp_path, small_spec_text):
    law = tmp_path / "law.json"
    law.write_text(json.dumps({"a": 2.28, "b": -1000, "c": -0.03, "d": 0.52}))
    _refused(tmp_path, _with_swarm(small_spec_text, f'law = "{law}"'),
             f"swarm.law='{law}': b=-1000.0: a*exp(-b*U) + c*U + d overflows at U = 15 m/s")
    _refused(tmp_path, _with_swarm(small_spec_text, 'law = "/dev/zero"'),
             "swarm.law='/dev/zero': is a character device, not a regular file")


def _map(tmp_path, yaml_text: str, image: bytes | None = None):
    if image is None:
        image = b"P5\n4 4\n255\n" + bytes([254]) * 16
    (tmp_path / "m.pgm").write_bytes(image)
    path = tmp_path / "m.yaml"
    path.write_text(yaml_text)
    return path


GOOD_MAP = "image: m.pgm\nresolution: 0.5\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"


def test_maps_must_exist_and_load(tmp_path, small_spec_text):
    missing = tmp_path / "nothere.yaml"
    _refused(tmp_path, _with_arena(small_spec_text, f'map = "{missing}"'), f"arena.map='{missing}': no such file")
    bad = _map(tmp_path, GOOD_MAP.replace("resolution: 0.5", "resolution: -1"))
    _refused(tmp_path, _with_arena(small_spec_text, f'map = "{bad}"'),
             f"arena.map='{bad}': map.resolution=-1: must be a number > 0 (m/cell)")
    huge = _map(tmp_path, GOOD_MAP, b"P5\n50000 50000\n255\n")
    _refused(tmp_path, _with_arena(small_spec_text, f'map = "{huge}"'),
             f"arena.map='{huge}': map.image.cells='50000x50000': 2500000000 cells, more than the 4194304 allowed")
    good = _map(tmp_path, GOOD_MAP)
    rc, out, err = _trials_check(tmp_path, _with_arena(small_spec_text, f'map = "{good}"'))
    assert rc == 0, err


def test_plume_frames_file_must_exist_and_load(tmp_path, small_spec_text):
    from sim.plumes.frames import write_frames

    spec = small_spec_text.replace('models = ["gaussian"]', 'models = ["gaussian", "file"]\npath = "PATH"')
    missing = tmp_path / "frames.npz"
    _refused(tmp_path, spec.replace("PATH", str(missing)), f"plume.path='{missing}': no such file")
    fifo = tmp_path / "frames.fifo"
    os.mkfifo(fifo)
    _refused(tmp_path, spec.replace("PATH", str(fifo)), f"plume.path='{fifo}': is a FIFO, not a regular file")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip at all")
    _refused(tmp_path, spec.replace("PATH", str(junk)), f"plume.path='{junk}': not a readable .npz file")
    x, y = np.linspace(0, 12, 5), np.linspace(0, 10, 4)
    write_frames(missing, [0.0], x, y, np.zeros((1, 4, 5)))
    rc, out, err = _trials_check(tmp_path, spec.replace("PATH", str(missing)))
    assert rc == 0, err


@pytest.mark.parametrize("old, new, expected", [
    ("time_limit_s = 20", "time_limit_s = 1e9", "trial.time_limit_s=1000000000.0: Input should be less than or equal to 86400"),
    ("max_formation_s = 120", "max_formation_s = inf", "trial.max_formation_s=inf: Input should be a finite number"),
])
def test_trial_timeouts_are_bounded(tmp_path, small_spec_text, old, new, expected):
    _refused(tmp_path, small_spec_text.replace(old, new), expected)


@pytest.mark.parametrize("make, reason", [
    (lambda p: p.symlink_to("/dev/zero"), "is a character device, not a regular file"),
    (lambda p: p.mkdir(), "is a directory, not a file"),
    (lambda p: p.write_bytes(b'name = "\xff"\n'), "is not UTF-8 text (invalid byte at offset 8)"),
])
def test_spec_that_is_not_a_text_file(tmp_path, make, reason):
    p = tmp_path / "bad.toml"
    make(p)
    r = subprocess.run([sys.executable, "-m", "swarmd.cli", "trials", "check", str(p)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"swarm trials: error: spec='{p}': {reason}"]
