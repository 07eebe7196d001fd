"""`swarm estop/start/stop/params/pose/wind/heartbeat` against real agents (the real Agent on the
real hardware driver, pty device emulators, a loopback router): one line per robot, exit status
0 only when every robot acknowledged, one line naming the culprit on bad input."""

import math
import os
import signal
import subprocess
import sys
import time

import pytest

from deploy_rig import REPO, SWARM, Station, wait_for
from sim.emulators.pty import PtyDevice
from swarmd import keys
from swarmd.bus import open_session
from swarmd.cli.main import main
from swarmd.heartbeat import HeartbeatSender
from swarmd.messages import receive_sample, DropCounter
from swarmd.zenoh_config import loopback_settings

POSES = {"r1": (6.0, 4.6, math.pi / 2), "r2": (6.1, 5.05, math.pi / 2), "r3": (6.0, 6.0, math.pi / 2)}


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    st = Station(tmp_path_factory.mktemp("console"), POSES)
    hb = HeartbeatSender(st.session, SWARM, source="station", period_s=0.2).start()
    try:
        st.agent("r1")
        st.agent("r2")
        st.agent("r3", initial=False)
        wait_for(lambda: set(st.listener.status) == {"r1", "r2", "r3"}, 20, what="three robots up")
        yield st
    finally:
        hb.stop()
        st.close()


def swarm(lab, capsys, *argv) -> tuple[int, list[str], list[str]]:
    capsys.readouterr()
    bus = ["--endpoint", lab.endpoint] + ([] if "--swarm" in argv else ["--swarm", SWARM])
    code = main([*argv, *bus])
    out, err = capsys.readouterr()
    return code, out.splitlines(), err.splitlines()


def test_estop_start_stop_params(lab, capsys):
    code, out, err = swarm(lab, capsys, "estop")
    assert code == 0, err
    assert [line.split(" (")[0] for line in out] == ["r1: estop ok", "r2: estop ok", "r3: estop ok"]
    wait_for(lambda: all(lab.still(r) for r in ("r1", "r2")), 0.2, step=0.005, what="wheels stopped")
    code, out, _ = swarm(lab, capsys, "start")
    assert code == 0 and out[0].startswith("r1: start ok") and "not moving yet: " in out[2] and "no_pose_fix" in out[2]
    code, out, _ = swarm(lab, capsys, "params", "--d1", "0.8", "--formation", "line", "--robot", "r1", "--robot", "r2")
    assert code == 0 and len(out) == 2
    code, out, err = swarm(lab, capsys, "params", "--set", "mu1=-1")
    assert code == 1 and all("REFUSED" in line and "bad_params: control.mu1" in line for line in out)
    assert err == ["swarm params: error: refused by r1, r2, r3"]
    code, out, _ = swarm(lab, capsys, "params", "--d1", "law")
    assert code == 0
    code, out, _ = swarm(lab, capsys, "stop", "--json")
    assert code == 0 and '"ok": true' in out[0]
    assert swarm(lab, capsys, "start")[0] == 0


def test_a_robot_that_does_not_acknowledge_is_named(lab, capsys):
    # A robot that holds its token but never answers (its agent is hung, or speaks protocol 1).
    ghost = open_session(loopback_settings("client", connect=[lab.endpoint]))
    token = ghost.liveliness().declare_token(keys.liveliness(SWARM, "ghost"))
    try:
        t0 = time.monotonic()
        code, out, err = swarm(lab, capsys, "estop", "--timeout", "1")
        assert code == 1 and "ghost: estop NOT ACKNOWLEDGED" in out and time.monotonic() - t0 < 3
        assert err == ["swarm estop: error: no acknowledgement within 1 s from ghost"]
        wait_for(lambda: all(lab.listener.status[r]["estop"] for r in ("r1", "r2", "r3")), 2, what="e-stopped")
    finally:
        token.undeclare()
        ghost.close()
    assert swarm(lab, capsys, "start")[0] == 0


def test_bad_input_is_one_line_naming_it(lab, capsys, tmp_path):
    code, out, err = swarm(lab, capsys, "estop", "--robot", "nobody")
    assert code == 2 and not out
    assert err == ["swarm estop: error: --robot='nobody': not a live robot of swarm lab (live: r1, r2, r3)"]
    code, _, err = swarm(lab, capsys, "params")
    assert code == 2 and len(err) == 1 and "give at least one of --d1" in err[0]
    code, _, err = swarm(lab, capsys, "pose", "--robot", "r3", "20", "6", "0", "--arena", "12", "10")
    assert code == 2 and err == ["swarm pose: error: --robot r3=[20.0, 6.0]: outside the arena [0, 12] x [0, 10] m"]
    poses = tmp_path / "poses.toml"
    poses.write_text("[poses]\nr1 = [6.0, 4.6, 1.57]\nr9 = [1.0, 1.0, 0.0]\n")
    code, _, err = swarm(lab, capsys, "pose", "--file", str(poses))
    assert code == 2 and len(err) == 1 and err[0].startswith("swarm pose: error: --robot='r9': not a live robot")
    poses.write_text("[poses]\nr1 = [6.0, 4.6, \"north\"]\n")
    code, _, err = swarm(lab, capsys, "pose", "--file", str(poses))
    assert code == 2 and len(err) == 1 and err[0].startswith("swarm pose: error: poses.r1[2]='north'")
    code, _, err = swarm(lab, capsys, "estop", "--swarm", "nosuchswarm", "--timeout", "0.5")
    assert code == 2 and err == [f"swarm estop: error: --swarm='nosuchswarm': no robot of this swarm is live on "
                                 f"{lab.endpoint}; swarms seen there: lab"]
    with pytest.raises(SystemExit) as info:
        main(["wind", "--speed", "-1", *lab.bus_args()])
    assert info.value.code == 2
    assert capsys.readouterr().err.splitlines() == ["swarm wind: error: argument --speed: --speed='-1': must be >= 0 (m/s)"]
    code = main(["estop", "--endpoint", "tcp/127.0.0.1:1", "--swarm", SWARM])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("swarm estop: error: --endpoint='tcp/127.0.0.1:1': cannot open")
    # the shipped client config retries forever (boot order on a robot); a console command does not
    dead = tmp_path / "client.json5"
    dead.write_text((REPO / "deploy" / "zenoh" / "client.json5").read_text().replace(
        "tcp/192.168.50.1:7447", "tcp/127.0.0.1:1"))
    t0 = time.monotonic()
    code = main(["stop", "--zenoh-config", str(dead), "--swarm", SWARM])
    err = capsys.readouterr().err.splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("swarm stop: error: --zenoh-config=")
    assert str(dead) in err[0] and "cannot open a Zenoh session" in err[0]
    assert time.monotonic() - t0 < 5
    code, _, err = swarm(lab, capsys, "heartbeat", "--source", "not valid", "--seconds", "1")
    assert code == 2 and err == ["swarm heartbeat: error: --source='not valid': must be 1-64 characters of [A-Za-z0-9_.:-]"]


def test_pose_fixes_from_the_command_line_and_a_file(lab, capsys, tmp_path):
    assert "no_pose_fix" in lab.listener.status["r3"]["faults"]
    code, out, err = swarm(lab, capsys, "pose", "--robot", "r3", "6.0", "6.0", "1.5708", "--arena", "12", "10")
    assert code == 0 and out[0].startswith("r3: pose_fix ok"), err
    wait_for(lambda: lab.listener.status["r3"]["pose_source"] == "odometry:fix", 3)
    code, out, err = swarm(lab, capsys, "pose", "--robot", "r3", "6.0", "6.0", "-1.5708")  # negative numbers
    assert code == 0, err
    poses = tmp_path / "poses.toml"
    true = lab.world.poses()
    poses.write_text("[arena]\nwidth_m = 12.0\nheight_m = 10.0\n\n[poses]\n"
                     + "".join(f"{r} = [{p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}]\n" for r, p in true.items()))
    code, out, err = swarm(lab, capsys, "pose", "--file", str(poses))
    assert code == 0 and [line.split(":")[0] for line in out] == ["r1", "r2", "r3"], err
    wait_for(lambda: all(lab.listener.status[r]["pose_source"] == "odometry:fix" for r in ("r1", "r2", "r3")), 3)


class Anemometer(PtyDevice):
    """An NMEA 0183 wind sensor on a pty: a true wind of 2 m/s from 270 degrees off its bow."""

    name = "anemometer"
    tick_period_s = 0.1

    def on_bytes(self, data: bytes) -> None:
        pass

    def tick(self, now: float) -> None:
        body = "WIMWV,270.0,T,2.0,M,A"
        x = 0
        for ch in body.encode():
            x ^= ch
        self.write(f"${body}*{x:02X}\r\n".encode())


def _winds(lab):
    drops = DropCounter()
    got = []
    sub = lab.session.declare_subscriber(keys.wind(SWARM), lambda s: got.append(receive_sample("wind", s, drops)))
    return got, sub


def test_wind_fixed_and_from_an_anemometer(lab, capsys):
    got, sub = _winds(lab)
    try:
        n_hb = len(lab.listener.heartbeats)
        code, _, err = swarm(lab, capsys, "wind", "--speed", "0.5", "--dir", "1.0", "--seconds", "1.2")
        assert code == 0 and "0.5 m/s towards 1 rad" in err[0]
        assert 4 <= len(got) <= 9  # 5 Hz
        assert got[-1]["wind"] == pytest.approx([0.5 * math.cos(1.0), 0.5 * math.sin(1.0)])
        assert any(h["source"].startswith("wind-") for h in lab.listener.heartbeats[n_hb:])
        wait_for(lambda: (lab.listener.status["r1"].get("last_wind_age_s") or 99) < 1.5, 3)

        dev = Anemometer()
        try:
            del got[:]
            code, _, err = swarm(lab, capsys, "wind", "--serial", dev.path, "--heading", "0", "--seconds", "1.5",
                                 "--no-heartbeat")
            assert code == 0, err
            assert got and got[-1]["wind"] == pytest.approx([0.0, -2.0], abs=1e-9)  # from the left: towards -y
        finally:
            dev.close()
        code, _, err = swarm(lab, capsys, "wind", "--serial", "/dev/swarmd-no-such-anemometer", "--seconds", "1")
        assert code == 1 and len(err) == 1 and "no such device /dev/swarmd-no-such-anemometer" in err[0]
    finally:
        sub.undeclare()


def test_heartbeat_command_runs_until_sigterm(lab):
    n = len(lab.listener.heartbeats)
    proc = subprocess.Popen([sys.executable, "-m", "swarmd.cli", "heartbeat", "--source", "hbcli", *lab.bus_args()],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        assert "swarm heartbeat: every 0.2 s on swarm/lab/heartbeat as hbcli" in proc.stderr.readline()
        wait_for(lambda: sum(h["source"] == "hbcli" for h in lab.listener.heartbeats[n:]) >= 3, 5)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
