"""`swarm sim` end to end, as a user runs it: outputs, the summary contract, determinism, bad flags."""

import json
import subprocess
import sys

import pytest

from swarmd.cli.main import main

CONTRACT = {"robots", "seed", "wind", "d1_m", "formation_error", "time_to_formation_s", "first_detection",
            "collisions", "dropped_messages", "final_poses"}


def _run(out, *extra):
    cmd = [sys.executable, "-m", "swarmd.cli.main", "sim", "--robots", "3", "--wind", "5", "--seconds", "8",
           "--seed", "4", "--plume", "filament", "--no-gif", "--quiet", "--out", str(out), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


def test_two_runs_one_seed_identical_logs(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    ra = _run(a)
    assert ra.returncode == 0, ra.stderr
    rb = _run(b)
    assert rb.returncode == 0, rb.stderr
    assert "serving Zenoh on tcp/127.0.0.1:" in ra.stdout
    ta, tb = (a / "trajectory.csv").read_bytes(), (b / "trajectory.csv").read_bytes()
    assert ta == tb and len(ta.splitlines()) == 1 + 80 * 3
    s = json.loads((a / "summary.json").read_text())
    assert CONTRACT <= set(s)
    assert s["robots"] == 3 and s["seed"] == 4 and s["wind"] == {"speed_mps": 5.0, "direction_rad": 0.0}
    assert len(s["final_poses"]) == 3 and all(len(p) == 3 for p in s["final_poses"])
    assert s["first_detection"] is None or set(s["first_detection"]) == {"t_s", "robot"}
    assert json.loads((b / "summary.json").read_text())["final_poses"] == s["final_poses"]
    assert sorted(p.name for p in a.glob("snapshot_*.png"))
    assert (a / "formation_error.png").stat().st_size > 1000


def test_fixed_endpoint_is_served(tmp_path):
    from swarmd.zenoh_config import free_tcp_port

    port = free_tcp_port()
    r = _run(tmp_path / "c", "--endpoint", f"tcp/127.0.0.1:{port}", "--robots", "1")
    assert r.returncode == 0, r.stderr
    assert f"serving Zenoh on tcp/127.0.0.1:{port}" in r.stdout


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["sim", "--wind", "-1"], "--wind='-1'"),
        (["sim", "--wind", "0"], "--wind='0'"),
        (["sim", "--robots", "0"], "--robots='0'"),
        (["sim", "--engine", "warp"], "--engine"),
        (["sim", "--engine", "batch", "--devices", "emulated"], "--devices='emulated'"),
        (["sim", "--wind-dir", "north"], "--wind-dir='north'"),
        (["sim", "--robots", "two"], "--robots='two'"),
        (["sim", "--plume", "smoke"], "--plume='smoke'"),
        (["sim", "--stability", "Z"], "plume.stability='Z'"),
        (["sim", "--endpoint", "localhost:7447"], "localhost:7447"),
        (["sim", "--law", "/no/such/law.json"], "/no/such/law.json"),
        (["sim", "--agents-per-process", "0"], "--agents-per-process='0'"),
        (["sim", "--agents-per-process", "many"], "--agents-per-process='many'"),
        (["sim", "--engine", "batch", "--agents-per-process", "2"], "--agents-per-process='2'"),
        (["sim", "--laser-beams", "0"], "--laser-beams"),
    ],
)
def test_bad_flags_name_the_flag(argv, needle, capsys, tmp_path):
    try:
        rc = main([*argv, "--out", str(tmp_path / "x"), "--no-gif", "--quiet"])
    except SystemExit as exc:  # argparse-level errors
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_map_sizes_the_arena_and_places_the_source(tmp_path):
    r = _run(tmp_path / "m", "--map", "sim/maps/lab.yaml", "--robots", "2", "--wind", "1")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "m" / "summary.json").read_text())
    assert all(0 < x < 8 and 0 < y < 6 for x, y, _ in s["final_poses"])  # inside the 8 x 6 m map
