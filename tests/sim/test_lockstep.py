"""The swarm in the lockstep sim: real swarmd processes over Zenoh, one sim server."""

import time

import msgpack
import numpy as np
import pytest
import zenoh

from sim.processes import SimSwarm
from sim.trial import TrialSetup
from swarmd import keys
from swarmd.zenoh_config import loopback_settings, to_zenoh_config

REGION = (14.6, 15.4, 19.6, 20.4)  # compact release region downwind of the source (3, 20)
#: the cell (swarmd/scope.py, 1 m at 5 m/s) at the middle of REGION: every robot there hears it
CELL = (15, 20)


def _gaps_ok(outcome, tol=0.10):
    fm = outcome["formation_error"]
    d1 = outcome["d1_m"]
    return fm, fm["gap_max_rel_error"] <= tol and fm["along_wind_spread_m"] <= tol * d1


def test_three_robots_form_a_cross_wind_line(swarm3):
    out = swarm3.run_trial(TrialSetup(seed=3, seconds=60, release_region=REGION))
    fm, ok = _gaps_ok(out)
    assert ok, fm
    assert out["established"] and out["time_to_formation_s"] < 60
    assert abs(out["d1_m"] - 0.370) < 1e-3  # eq 9 at 5 m/s
    assert out["collisions"] == 0 and out["dropped_messages"] == 0


def test_same_seed_same_trajectory(swarm3):
    a = swarm3.run_trial(TrialSetup(seed=11, seconds=15, release_region=REGION))
    b = swarm3.run_trial(TrialSetup(seed=11, seconds=15, release_region=REGION))
    c = swarm3.run_trial(TrialSetup(seed=12, seconds=15, release_region=REGION))
    assert len(a["trajectory"]) == 150 * 3
    assert a["trajectory"] == b["trajectory"]  # bit-identical floats
    assert a["trajectory"] != c["trajectory"]


def test_hyperball_is_not_a_line(swarm3):
    out = swarm3.run_trial(TrialSetup(seed=3, seconds=40, formation="hyperball", release_region=REGION))
    pos = np.array(out["final_poses"])[:, :2]
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)[np.triu_indices(3, 1)]
    # three robots at mutual distance ~D1: a triangle, not a line
    assert np.all(np.abs(d - out["d1_m"]) < 0.15 * out["d1_m"]), d
    assert out["formation_error"]["along_wind_spread_m"] > 0.2 * out["d1_m"]


def test_malformed_state_messages_are_counted_not_fatal(swarm3):
    cfg = to_zenoh_config(loopback_settings("client", connect=[swarm3.endpoint]))
    with zenoh.open(cfg) as s:
        key = keys.state_in_cell(swarm3.swarm_id, "r01", CELL)
        junk = [b"\xc1\xff", msgpack.packb({"v": 1, "robot": "r01"}), msgpack.packb({"v": 7}),
                msgpack.packb({"v": 1, "robot": "r01", "seq": 10**9, "t": float("nan"), "pose": [0, 0, 0],
                               "wind": [1, 0], "gas": 0.0, "detection": False}),
                msgpack.packb({"v": 1, "robot": "r02", "seq": 10**9, "t": 0.0, "pose": [0, 0, 0],
                               "wind": [1, 0], "gas": 0.0, "detection": False}),  # r02 on r01's key
                b"x" * 100000]
        for _ in range(5):
            for j in junk:
                s.put(key, j, congestion_control=zenoh.CongestionControl.BLOCK)  # the default may drop
        time.sleep(2.0)
        out = swarm3.run_trial(TrialSetup(seed=3, seconds=30, release_region=REGION))
    assert out["robots"] == 3 and not out["lost_robots"]
    assert all(p.poll() is None for p in swarm3.procs.values())  # every agent still running
    status = swarm3.server.status
    assert set(status) == {"r00", "r01", "r02"}
    drops = {}
    for st in status.values():
        for k, v in st["drops"].items():
            drops[k] = drops.get(k, 0) + v
    # each of the three agents dropped each junk message (the oversized one is dropped by size)
    assert drops.get("state:not_msgpack", 0) >= 3 * 5
    assert drops.get("state:bad_version", 0) >= 3 * 5
    assert drops.get("state:non_finite", 0) >= 3 * 5
    assert drops.get("state:key_mismatch", 0) >= 3 * 5
    assert drops.get("state:too_large", 0) >= 3 * 5
    # the junk came before the trial: the trial's own count (dropped_messages) need not include it
    assert 0 <= out["dropped_messages"] <= sum(drops.values())
    _fm, ok = _gaps_ok(out, tol=0.15)
    assert ok  # the line still forms


def test_killed_agent_leaves_peer_tables_quickly():
    with SimSwarm(3, {"wind": {"speed_mps": 5.0}}, seed=1) as s:
        killed = {}

        def on_tick(w):
            if w.tick == 50 and not killed:
                s.kill_agent("r02")
                killed["at"] = time.monotonic()
            if killed and "seen" not in killed:
                lost = {e["robot"] for e in s.server.events if e["kind"] == "peer_lost" and e["detail"].startswith("r02")}
                if lost >= {"r00", "r01"}:
                    killed["seen"] = time.monotonic() - killed["at"]

        out = s.run_trial(TrialSetup(seed=5, seconds=20, release_region=REGION), progress=on_tick)
        deadline = time.monotonic() + 5
        while "seen" not in killed and time.monotonic() < deadline:
            on_tick(s.server.world)
            time.sleep(0.05)
    assert [r["robot"] for r in out["lost_robots"]] == ["r02"]
    assert out["robot_ids"] == ["r00", "r01", "r02"] and len(out["final_poses"]) == 2
    assert "seen" in killed and killed["seen"] < 3.0, killed  # both survivors dropped r02
    assert out["ticks"] == 200  # the others went on to the end


@pytest.mark.slow
def test_ten_robots_form_a_cross_wind_line():
    with SimSwarm(10, {"wind": {"speed_mps": 5.0}}, seed=1) as s:
        out = s.run_trial(TrialSetup(seed=1, seconds=100))
    fm, ok = _gaps_ok(out)
    assert ok, fm
    assert fm["n_groups"] == 1 and out["collisions"] == 0


def test_agents_die_with_a_killed_launcher(tmp_path):
    """SIGKILL of the launcher (e.g. a supervisor) must not leave agent processes behind."""
    import os
    import subprocess
    import sys

    script = tmp_path / "launch.py"
    script.write_text(
        "import os\nfrom sim.processes import SimSwarm\n"
        "s = SimSwarm(2, seed=1); s.start()\n"
        "print(' '.join(str(p.pid) for p in s.procs.values()), flush=True)\n"
        "os.kill(os.getpid(), 9)\n"
    )
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    pids = [int(p) for p in r.stdout.split()]
    assert len(pids) == 2
    deadline = time.monotonic() + 10
    alive = pids
    while alive and time.monotonic() < deadline:
        alive = [p for p in pids if os.path.exists(f"/proc/{p}") and "zombie" not in open(f"/proc/{p}/status").read()]
        time.sleep(0.1)
    assert not alive
