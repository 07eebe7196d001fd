"""`swarm sim --devices emulated`: agents drive the world through the real hardware drivers."""

import json
import subprocess
import sys


def test_emulated_devices_swarm_forms_a_line(tmp_path):
    out = tmp_path / "emu"
    r = subprocess.run([sys.executable, "-m", "swarmd.cli.main", "sim", "--devices", "emulated", "--robots", "3",
                        "--wind", "1", "--seconds", "25", "--seed", "2", "--no-gif", "--quiet", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["time_to_formation_s"] is not None, s["formation_metrics"]
    fm = s["formation_metrics"]
    assert fm["gap_max_rel_error"] < 0.2 and fm["along_wind_spread_m"] < 0.2 * s["d1_m"], fm
    assert abs(s["d1_m"] - 0.719) < 1e-3  # eq 9 at 1 m/s
    cfg = (out / "agents" / "r00.toml").read_text()
    assert 'kind = "hardware"' in cfg and "[driver.roomba]" in cfg  # the real drivers, not the sim one
