"""`swarm ls` against a live simulated swarm of real agents (a real `swarm` subprocess, a real
Zenoh router on loopback), its manners (`| head`, one-line errors within seconds), and malformed
messages counted and skipped."""

from __future__ import annotations

import json
import math
import subprocess
import threading
import time

import msgpack
import pytest
import zenoh

from swarmd import keys
from swarmd.cli.live import RobotView
from swarmd.cli.ls import table_lines
from swarmd.messages import pack

from console_helpers import LiveSim, ls_json, run_swarm, swarm_cmd


@pytest.fixture(scope="module")
def sim():
    with LiveSim(3) as s:
        yield s


def client(endpoint: str):
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(cfg)


def test_ls_lists_every_live_robot_with_its_state_and_status(sim):
    doc = ls_json(sim)
    assert doc["swarm"] == sim.swarm_id  # found without --swarm: the only swarm there
    rows = {r["robot"]: r for r in doc["robots"]}
    assert sorted(rows) == sim.robot_ids
    truth = sim.world_poses()
    for rid, r in rows.items():
        assert r["alive"] and r["mode"] == "running" and r["running"] is True and r["estop"] is False
        assert r["faults"] == [] and r["dropped_messages"] == 0
        assert r["last_heard_s"] is not None and r["last_heard_s"] < 2.0
        assert r["wind"] == pytest.approx([1.0, 0.0], abs=0.3)
        assert isinstance(r["gas"], float) and isinstance(r["detection"], bool)
        # the pose the robot published a moment ago is where the world has it (robots move < 0.3 m/s)
        assert math.dist(r["pose"][:2], truth[rid][:2]) < 1.0
    assert doc["console_drops"] == {}

    proc = run_swarm("ls", "--endpoint", sim.endpoint, "--swarm", sim.swarm_id, "--robot", "r01", "--listen", "10")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == f"swarm {sim.swarm_id}: 1 live robots"
    assert lines[1].split() == ["ROBOT", "MODE", "X", "Y", "HEAD", "WIND", "GAS", "DET", "FAULTS", "BATT", "DROPS", "HEARD"]
    assert len(lines) == 3 and lines[2].split()[:2] == ["r01", "running"]


def test_ls_watch_into_head_ends_quietly(sim):
    cmd = " ".join(swarm_cmd() + ["ls", "--watch", "--json", "--endpoint", sim.endpoint])
    proc = subprocess.run(["bash", "-o", "pipefail", "-c", f"{cmd} | head -n 2"], capture_output=True,
                          text=True, timeout=60)
    docs = [json.loads(line) for line in proc.stdout.splitlines()]
    assert len(docs) == 2 and all(len(d["robots"]) == 3 for d in docs)
    assert proc.stderr == ""  # no BrokenPipeError traceback
    assert proc.returncode == 141  # like a program ended by SIGPIPE


def test_malformed_messages_are_counted_and_skipped(sim):
    """Garbage, a state on another robot's key and a bad status, sent while `swarm ls` listens."""
    pub = client(sim.endpoint)
    stop = threading.Event()
    s = sim.swarm_id

    def flood():
        forged = pack("state", {"robot": "r02", "seq": 10**6, "t": 0.0, "pose": [99.0, 99.0, 0.0],
                                "wind": [0.0, 0.0], "gas": 9.0, "detection": True})
        while not stop.is_set():
            pub.put(keys.state(s, "r00"), b"\xc1 not msgpack", congestion_control=zenoh.CongestionControl.BLOCK)
            pub.put(keys.state(s, "r00"), forged, congestion_control=zenoh.CongestionControl.BLOCK)
            pub.put(keys.status(s, "r01"), msgpack.packb({"v": 1, "robot": "r01", "t": "x"}),
                    congestion_control=zenoh.CongestionControl.BLOCK)
            time.sleep(0.05)

    th = threading.Thread(target=flood, daemon=True)
    th.start()
    try:
        doc = ls_json(sim)
    finally:
        stop.set()
        th.join(5)
        pub.close()
    drops = doc["console_drops"]
    assert drops.get("state:not_msgpack", 0) >= 1
    assert drops.get("state:key_mismatch", 0) >= 1
    assert drops.get("status:bad_field", 0) >= 1
    rows = {r["robot"]: r for r in doc["robots"]}
    assert sorted(rows) == sim.robot_ids  # nothing forged became a robot or moved one
    assert all(r["pose"][0] < 50 for r in rows.values())


@pytest.mark.parametrize("args, field", [
    (["--swarm", "no-such-swarm"], "--swarm='no-such-swarm'"),
    (["--robot", "r77"], "--robot='r77'"),
    (["--swarm", "bad/id"], "--swarm='bad/id'"),
])
def test_unknown_swarm_or_robot_is_one_line(sim, args, field):
    t0 = time.monotonic()
    proc = run_swarm("ls", "--endpoint", sim.endpoint, *args)
    assert proc.returncode == 2
    assert proc.stdout == "" and proc.stderr.count("\n") == 1 and field in proc.stderr, proc.stderr
    assert time.monotonic() - t0 < 15


def test_unreachable_endpoint_and_bad_endpoint_are_one_line():
    from swarmd.zenoh_config import free_tcp_port

    t0 = time.monotonic()
    proc = run_swarm("ls", "--endpoint", f"tcp/127.0.0.1:{free_tcp_port()}", "--timeout", "1")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "cannot open a Zenoh session within 1 s" in proc.stderr
    assert time.monotonic() - t0 < 10
    proc = run_swarm("ls", "--endpoint", "127.0.0.1:7447")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--endpoint" in proc.stderr


def test_the_table_shows_v2_status_fields_and_works_without_them():
    """Protocol v2 statuses carry faults and a battery; v1 ones do not (old agents)."""
    v1 = {"robot": "r1", "t": 1.0, "running": True, "estop": False, "overruns": 0, "loops": 5, "drops": {"state:bad_field": 2}}
    v2 = {**v1, "robot": "r2", "faults": ["heartbeat_lost", "stale:wind"], "battery": {"percent": 81.4, "voltage_v": 14.2},
          "moving_allowed": False, "pose_source": "odometry"}
    state = {"robot": "r1", "seq": 3, "tick": -1, "t": 1.0, "pose": [1.0, 2.0, math.pi / 2], "wind": [0.0, 2.0],
             "gas": 0.5, "detection": True}
    a = RobotView("r1", alive=True, state=state, status=v1, heard=0.0, event_faults={"bump"})
    b = RobotView("r2", alive=True, state={**state, "robot": "r2"}, status=v2, heard=0.0)
    ra, rb = a.row(0.5), b.row(0.5)
    assert ra["faults"] == ["bump"] and ra["battery"] is None and ra["dropped_messages"] == 2
    assert rb["faults"] == ["heartbeat_lost", "stale:wind"] and rb["battery"]["percent"] == 81.4
    assert rb["pose_source"] == "odometry" and rb["moving_allowed"] is False
    lines = table_lines([ra, rb])
    assert lines[1].split() == ["r1", "running", "1.00", "2.00", "90", "2.00m/s@90", "0.5", "YES", "bump", "-", "2", "0.5s"]
    assert lines[2].split()[:2] == ["r2", "running(held)"]
    assert "heartbeat_lost,stale:wind" in lines[2] and "81%" in lines[2]
    estopped = RobotView("r3", alive=True, status={**v1, "estop": True})
    assert estopped.mode() == "estop" and RobotView("r4").mode() == "lost" and RobotView("r5", alive=True).mode() == "unknown"


def test_ls_sees_hundreds_of_robots(tmp_path):
    """Beyond 256 tokens the default liveliness handler hangs (docs/operate.md): ls uses callbacks."""
    from swarmd.zenoh_config import free_tcp_port

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    rcfg = zenoh.Config()
    rcfg.insert_json5("mode", '"router"')
    rcfg.insert_json5("listen/endpoints", json.dumps([endpoint]))
    rcfg.insert_json5("scouting/multicast/enabled", "false")
    router = zenoh.open(rcfg)
    holder = client(endpoint)
    try:
        tokens = [holder.liveliness().declare_token(keys.liveliness("big", f"r{i:03d}")) for i in range(300)]
        t0 = time.monotonic()
        proc = run_swarm("ls", "--json", "--endpoint", endpoint, "--listen", "0")
        assert proc.returncode == 0, proc.stderr
        doc = json.loads(proc.stdout)
        assert len(doc["robots"]) == 300 and all(r["mode"] == "unknown" and r["alive"] for r in doc["robots"])
        assert time.monotonic() - t0 < 20
        del tokens
    finally:
        holder.close()
        router.close()


@pytest.mark.parametrize("args, field", [
    (["--zenoh-config", "/nonexistent/client.json5"], "--zenoh-config"),
    (["--user", "observer", "--password-file", "/nonexistent/pw"], "--password-file"),
    (["--user", "observer", "--password-file", "/dev/zero"], "--password-file"),
    (["--user", "observer"], "--user/--password-file"),
])
def test_bad_connection_files_are_one_line(args, field):
    proc = run_swarm("ls", *args)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and proc.stderr.startswith(f"swarm ls: error: {field}")
