"""`swarm probe` and `swarm gas-calibrate` against the device emulators on real ptys."""

import json
import os

import numpy as np
import pytest

from sim.emulators import EmulatedRobot
from sim.emulators.gas import EmulatedChannel, GasBridgeEmulator
from sim.emulators.realtime import RealtimeLoop
from sim.emulators.roomba import RoombaEmulator
from sim.emulators.urg import UrgEmulator
from sim.world import World
from swarmd.cli import main as probe  # probe.main(["probe", ...]) is `swarm probe ...`


@pytest.fixture
def devices():
    r, u = RoombaEmulator(baudrate=57600), UrgEmulator(serial_number="H0912345")
    g = GasBridgeEmulator([EmulatedChannel("front", "tgs2620", 10e3, 5.0, 20e3),
                           EmulatedChannel("back", "mics5521", 100e3, 5.0, 300e3)])
    beams = np.linspace(-2.09, 2.09, 683)
    ranges = np.where(beams > 0, 1.25, np.inf)
    ranges[beams > 1.5] = 0.4
    u.set_scan(ranges, beams)
    r.enc = [1234, -5]
    r.set_hazards(bump_right=True)
    yield r, u, g
    for d in (r, u, g):
        d.close()


def test_probe_json_reports_every_device(devices, capsys):
    r, u, g = devices
    rc = probe.main(["probe", "--roomba", r.path, "--urg", u.path, "--gas", g.path,
                     "--channel", "front:tgs2620:10000", "--channel", "back:mics5521:100000:5.0", "--json"])
    report = json.loads(capsys.readouterr().out)
    assert rc == 0
    ro = report["roomba"]
    assert ro["baud"] == 57600 and ro["oi_mode"] == "passive"
    assert ro["battery_voltage_v"] == pytest.approx(16.1) and ro["current_a"] == pytest.approx(-0.9)
    assert (ro["charge_mah"], ro["capacity_mah"], ro["charging_state"]) == (2400, 2696, "not_charging")
    assert ro["bumps"] == {"left": False, "right": True} and not any(ro["cliffs"].values())
    assert ro["encoder_counts"] == {"left": 1234, "right": -5}
    ur = report["urg"]
    assert ur["model"].startswith("URG-04LX") and ur["serial"] == "H0912345" and ur["firmware"].startswith("3.4")
    assert ur["steps"] == 682 and 0 < ur["valid_returns"] < 682
    assert ur["min_range_m"] == pytest.approx(0.4) and ur["max_range_m"] == pytest.approx(1.25)
    ga = report["gas"]
    assert [c["name"] for c in ga["channels"]] == ["front", "back"]
    front, back = ga["channels"]
    assert front["voltage_v"] == pytest.approx(5.0 * 10 / 30, abs=0.005)
    assert front["rs_ohm"] == pytest.approx(20e3, rel=0.005) and back["rs_ohm"] == pytest.approx(300e3, rel=0.01)
    assert front["r0_source"] == "typical" and front["rs_r0"] == pytest.approx(1.0, rel=0.01)


def test_probe_failures_have_clear_messages(tmp_path, capsys):
    r = RoombaEmulator()
    r.asleep = True
    try:
        rc = probe.main(["probe", "--roomba", r.path, "--urg", str(tmp_path / "ttyACM9"), "--json"])
    finally:
        r.close()
    report = json.loads(capsys.readouterr().out)
    assert rc == 1
    assert "asleep or off" in report["roomba"]["error"] and report["roomba"]["cause"] == "serial:roomba"
    assert "no such device" in report["urg"]["error"]
    master, slave = os.openpty()
    try:
        rc = probe.main(["probe", "--gas", os.ttyname(slave)])
    finally:
        os.close(master)
        os.close(slave)
    assert rc == 1 and "no reply to ID" in capsys.readouterr().out


def test_probe_hints_at_the_6xx_mode_bug(capsys):
    r = RoombaEmulator(mode_report_offset=1)  # a 6xx reporting every mode one too high
    try:
        assert probe.main(["probe", "--roomba", r.path, "--json"]) == 0
    finally:
        r.close()
    ro = json.loads(capsys.readouterr().out)["roomba"]
    # right after Start the robot is Passive; reading Safe there is the off-by-one bug
    assert ro["oi_mode"] == "safe" and "mode_report_offset = 1" in ro["hint"]


def test_probe_argument_errors_exit_2(capsys):
    assert probe.main(["probe"]) == 2
    assert "--roomba/--urg/--gas" in capsys.readouterr().err
    assert probe.main(["probe", "--urg", "/dev/null", "--move"]) == 2
    with pytest.raises(SystemExit):
        probe.main(["probe", "--gas", "x", "--channel", "bad"])


def test_probe_reads_ports_from_a_robot_config(devices, tmp_path, capsys):
    r, u, g = devices
    cfg = tmp_path / "robot.toml"
    cfg.write_text(f'robot_id = "r1"\n[driver]\nkind = "hardware"\n[driver.roomba]\nport = "{r.path}"\n'
                   f'[driver.gas]\nport = "{g.path}"\n'
                   f'[[driver.gas.channels]]\nname = "front"\nmodel = "tgs2620"\nr_load_ohm = 10000.0\nr0_ohm = 25000.0\n')
    assert probe.main(["probe", "--config", str(cfg), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) == {"roomba", "gas"}
    (front,) = report["gas"]["channels"]
    assert front["r0_source"] == "calibration" and front["rs_r0"] == pytest.approx(0.8, rel=0.01)


def test_move_test_drives_a_short_bounded_distance(capsys):
    world = World({"arena": {"width_m": 6.0, "height_m": 6.0}, "plume": {"source_xy": [1.0, 3.0]}}, seed=0)
    world.add_robot("r1", (3.0, 3.0, 0.0))
    em = EmulatedRobot(world, "r1")
    loop = RealtimeLoop(world, {"r1": em}).start()
    try:
        rc = probe.main(["probe", "--roomba", em.ports["roomba"], "--move", "--json"])
    finally:
        loop.stop()
        em.close()
    move = json.loads(capsys.readouterr().out)["roomba"]["move"]
    assert rc == 0 and move["ok"]
    # 5 cm/s for 1 s with the world's acceleration limit: about 4.7 cm, less if the machine is loaded
    assert 0.005 < move["forward_odometry_m"] <= 0.06
    assert move["final_offset_m"] < 0.02  # and back again
    assert np.hypot(*(world.poses()["r1"][:2] - [3.0, 3.0])) < 0.02


def test_gas_calibrate_writes_r0(tmp_path, capsys):
    g = GasBridgeEmulator([EmulatedChannel("a", "tgs2620", 10e3, 5.0, 18e3)], rate_hz=20, noise_counts=0.5)
    out = tmp_path / "cal.json"
    try:
        rc = probe.main(["gas-calibrate", "--gas", g.path, "--channel", "a:tgs2620:10000",
                         "--seconds", "0.6", "--out", str(out)])
    finally:
        g.close()
    assert rc == 0
    doc = json.loads(out.read_text())
    (ch,) = doc["channels"]
    assert doc["schema"] == "swarmd.gas-calibration/1" and doc["samples"] >= 5
    assert ch["r0_ohm"] == pytest.approx(18e3, rel=0.01) and ch["settled"]
    assert "wrote" in capsys.readouterr().out


def test_gas_calibrate_on_a_silent_port_fails_cleanly(capsys):
    master, slave = os.openpty()
    try:
        rc = probe.main(["gas-calibrate", "--gas", os.ttyname(slave), "--channel", "a:tgs2620:10000",
                         "--seconds", "0.2", "--out", "/nonexistent/cal.json"])
    finally:
        os.close(master)
        os.close(slave)
    assert rc == 1 and "no reply to ID" in capsys.readouterr().err
