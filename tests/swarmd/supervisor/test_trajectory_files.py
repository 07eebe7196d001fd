"""Every trajectory file the project writes has the one schema (swarmd.trajectory) and reads back by
column name: `swarm sim`'s trajectory.csv (sim.output.write_trajectory) and `swarm trials export
--csv F --trajectory ID` (it once wrote 8 names over 10 columns, so `gas` held the speeds)."""

import csv
import math
import subprocess
import sys
from pathlib import Path

import pytest

from sim.batch import BatchEngine
from sim.output import write_trajectory
from sim.trial import TrialSetup
from swarmd.supervisor.records import CampaignStore
from swarmd.trajectory import TRAJECTORY_COLUMNS

REPO = Path(__file__).resolve().parents[3]
SPEC = """
name = "traj"
master_seed = 5
repetitions = 1
[arena]
width_m = 12
height_m = 10
[source]
xy = [1.5, 5.0]
[wind]
speeds_mps = [1.0]
[swarm]
robots = [3]
formations = ["line"]
d1_m = [0.6]
release_region = { xmin = 3.0, xmax = 4.5, ymin = 4.2, ymax = 5.8 }
[trial]
time_limit_s = 10
max_formation_s = 40
trajectory_stride = 3
[world.gas]
tau_s = 0.0
"""


def _read(path) -> list[dict]:
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames) == TRAJECTORY_COLUMNS
        rows = list(reader)
    assert rows and all(len(r) == len(TRAJECTORY_COLUMNS) and None not in r for r in rows)
    return rows


def _check_by_name(rows, v_max=0.1, omega_max=1.0) -> None:
    """Each column holds what its name says (a shifted column would break one of these)."""
    for r in rows:
        assert int(r["tick"]) >= 0 and float(r["t_s"]) == pytest.approx(int(r["tick"]) * 0.1)
        assert r["robot"].startswith("r")
        assert -math.pi <= float(r["theta_rad"]) <= math.pi
        assert 0.0 <= float(r["v_cmd_mps"]) <= v_max + 1e-12
        assert abs(float(r["omega_cmd_rps"])) <= omega_max + 1e-12
        assert float(r["gas"]) >= 0.0 and r["detection"] in ("0", "1")
    assert any(float(r["v_cmd_mps"]) > 0 for r in rows) and any(float(r["omega_cmd_rps"]) != 0 for r in rows)


def test_swarm_sim_trajectory_reads_back_by_name(tmp_path):
    out = BatchEngine(3, {"wind": {"speed_mps": 1.0}, "gas": {"tau_s": 0.0}}).run_trial(
        TrialSetup(seed=3, seconds=20.0, release_region=(9.0, 10.5, 19.0, 21.0)))
    path = tmp_path / "trajectory.csv"
    write_trajectory(path, out["trajectory"])
    rows = _read(path)
    _check_by_name(rows)
    # the same values as the outcome, column by column
    for r, raw in zip(rows, out["trajectory"]):
        assert [r[c] for c in ("tick", "robot", "detection")] == [str(raw[0]), raw[2], str(raw[9])]
        assert [float(r[c]) for c in ("x_m", "y_m", "theta_rad", "v_cmd_mps", "omega_cmd_rps", "gas")] == \
            [raw[3], raw[4], raw[5], raw[6], raw[7], raw[8]]


def test_trials_export_trajectory_reads_back_by_name(tmp_path):
    spec = tmp_path / "t.toml"
    spec.write_text(SPEC)
    db = tmp_path / "t.sqlite"
    run = subprocess.run([sys.executable, "-m", "swarmd.cli", "trials", "run", str(spec), "--db", str(db),
                          "--no-progress", "--executor", "local:1"], cwd=REPO, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    out = tmp_path / "traj.csv"
    exp = subprocess.run([sys.executable, "-m", "swarmd.cli", "trials", "export", "--db", str(db), "--csv", str(out),
                          "--trajectory", "1"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert exp.returncode == 0, exp.stderr
    rows = _read(out)
    _check_by_name(rows)
    with CampaignStore(db) as store:
        stored = store.trajectory(1)
    assert len(rows) == len(stored)
    for r, s in zip(rows, stored):
        assert float(r["v_cmd_mps"]) == s["v"] and float(r["omega_cmd_rps"]) == s["omega"]
        assert float(r["gas"]) == s["gas"] and int(r["detection"]) == s["detection"]
        assert (float(r["x_m"]), float(r["y_m"]), float(r["theta_rad"])) == (s["x"], s["y"], s["theta"])
