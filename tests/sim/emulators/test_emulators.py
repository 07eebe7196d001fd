"""The device emulators speak their protocols as the real devices do (checked with the codecs over
real ptys), and EmulatedRobot turns world motion into encoder counts, bumps, scans and gas."""

import math
import time

import numpy as np
import pytest
import serial

from drivers.gas import protocol
from drivers.roomba import oi
from drivers.roomba.odometry import Geometry, wrap_delta
from drivers.roomba.packets import decode_reply, reply_length
from drivers.roomba.stream import StreamParser, split_banner
from drivers.urg import scip
from sim.emulators import EmulatedRobot, driver_config
from sim.emulators.gas import GasBridgeEmulator
from sim.emulators.roomba import BANNER, RoombaEmulator
from sim.emulators.urg import UrgEmulator
from sim.world import World


def wait_for(pred, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    raise AssertionError("condition not met in time")


def read_for(port, seconds):
    out = bytearray()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out += port.read(4096)
    return bytes(out)


def read_n(port, n, timeout=1.0):
    out = bytearray()
    end = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < end:
        out += port.read(n - len(out))
    return bytes(out)


# ----------------------------------------------------------------- Roomba

@pytest.fixture
def roomba():
    e = RoombaEmulator()
    p = serial.Serial(e.path, 115200, timeout=0.05)
    yield e, p
    p.close()
    e.close()


def test_roomba_off_until_start_and_modes(roomba):
    e, p = roomba
    p.write(oi.safe() + oi.drive_direct(100, 100))
    wait_for(lambda: e.commands_seen[-2:] == ["SAFE", "DRIVE_DIRECT"])
    assert e.mode == oi.Mode.OFF and e.right_mm_s == 0  # Off listens only for Start
    p.write(oi.start() + oi.drive_direct(100, 100))
    wait_for(lambda: e.commands_seen[-2:] == ["START", "DRIVE_DIRECT"])
    assert e.mode == oi.Mode.PASSIVE and e.right_mm_s == 0  # Passive: no actuators
    p.write(oi.safe() + oi.drive_direct(300, -200))
    wait_for(lambda: e.mode == oi.Mode.SAFE and (e.right_mm_s, e.left_mm_s) == (300, -200))
    p.write(oi.stop())
    wait_for(lambda: e.mode == oi.Mode.OFF and e.right_mm_s == 0)


def test_roomba_drive_radius_to_wheels(roomba):
    e, p = roomba
    p.write(oi.start() + oi.full() + oi.drive(200, 500))
    half = 117.5
    wait_for(lambda: e.right_mm_s == int(200 * (500 + half) / 500) and e.left_mm_s == int(200 * (500 - half) / 500))
    p.write(oi.drive(100, oi.RADIUS_SPIN_CCW))
    wait_for(lambda: (e.right_mm_s, e.left_mm_s) == (100, -100))
    p.write(oi.drive(150, oi.RADIUS_STRAIGHT))
    wait_for(lambda: (e.right_mm_s, e.left_mm_s) == (150, 150))


def test_roomba_query_and_stream_frames_decode(roomba):
    e, p = roomba
    e.enc = [-7, 32767]
    p.write(oi.start() + oi.query_list([22, 35, 43, 44]))
    v = decode_reply([22, 35, 43, 44], read_n(p, reply_length([22, 35, 43, 44])))
    assert v["voltage_v"] == pytest.approx(16.1) and v["oi_mode"] == 1
    assert (v["left_encoder_counts"], v["right_encoder_counts"]) == (-7, 32767)
    p.write(oi.stream([7, 35, 43, 44]))
    wait_for(lambda: e.streaming)
    n0 = e.frames_sent
    parser = StreamParser([7, 35, 43, 44])
    frames = parser.feed(read_for(p, 0.3))
    assert parser.corrupt_frames == 0 and len(frames) >= 5
    assert e.frames_sent - n0 <= 0.3 / 0.015 + 2  # never faster than one every 15 ms
    p.write(oi.pause_resume_stream(False))
    wait_for(lambda: not e.streaming)
    time.sleep(0.05)
    p.reset_input_buffer()
    assert read_for(p, 0.1) == b""


def test_roomba_reset_prints_the_banner(roomba):
    e, p = roomba
    p.write(oi.start() + oi.reset())
    lines, rest = split_banner(read_n(p, len(BANNER)))
    assert any("release-3.3.0" in line for line in lines) and rest == b""
    assert e.mode == oi.Mode.OFF


def test_roomba_wrong_baud_is_not_heard():
    e = RoombaEmulator(baudrate=115200)
    p = serial.Serial(e.path, 57600, timeout=0.05)
    try:
        p.write(oi.start())
        wait_for(lambda: e.dropped_wrong_baud == 1)
        assert e.mode == oi.Mode.OFF
        p.baudrate = 115200
        p.write(oi.start())
        wait_for(lambda: e.mode == oi.Mode.PASSIVE)
    finally:
        p.close()
        e.close()


def test_roomba_encoders_follow_commanded_direction_and_wrap():
    e = RoombaEmulator()
    try:
        g = e.geometry
        e.enc = [32760, 32760]
        e.advance(20 * g.m_per_tick, 20 * g.m_per_tick)  # command 0: counts go up
        assert e.enc == [-32756, -32756]
        e.left_mm_s = e.right_mm_s = -100
        e.advance(30 * g.m_per_tick, 30 * g.m_per_tick)
        assert wrap_delta(e.enc[0], -32756) == -30
    finally:
        e.close()


def test_roomba_safe_mode_cliff_drops_to_passive():
    e = RoombaEmulator()
    try:
        e.mode, e.right_mm_s = oi.Mode.SAFE, 200
        e.set_hazards(cliff_left=True)
        assert e.mode == oi.Mode.PASSIVE and e.right_mm_s == 0
        e._handle(oi.OICommand(oi.Op.SAFE))  # refused while the hazard lasts
        assert e.mode == oi.Mode.PASSIVE
        e.set_hazards(cliff_left=False)
        e._handle(oi.OICommand(oi.Op.SAFE))
        assert e.mode == oi.Mode.SAFE
    finally:
        e.close()


# ----------------------------------------------------------------- URG

@pytest.fixture
def urg():
    e = UrgEmulator()
    p = serial.Serial(e.path, 115200, timeout=0.05)
    yield e, p
    p.close()
    e.close()


def exchange(p, line, replies=1, timeout=3.0):
    """Send one command line, return the reply events once `replies` of them have arrived."""
    conn = scip.ScipConnection()
    p.write(conn.send(line))
    events = []
    end = time.monotonic() + timeout
    while len(events) < replies and time.monotonic() < end:
        events += conn.receive(p.read(4096))
    return events


def test_urg_status_codes(urg):
    e, p = urg
    (r,) = exchange(p, scip.gd(44, 725))
    assert r.status == "10"  # laser off: BM first
    (r,) = exchange(p, scip.bm())
    assert r.status == "00"
    (r,) = exchange(p, scip.bm())
    assert r.status == "02" and r.ok  # already on
    (r,) = exchange(p, b"GD0044080001\n")
    assert r.status == "04"
    (r,) = exchange(p, b"GD0700010001\n")
    assert r.status == "05"
    (r,) = exchange(p, b"XX\n")
    assert r.status == "0E"
    (r,) = exchange(p, scip.scip2())
    assert r.status == "0E"  # already in SCIP 2.0


def test_urg_scan_from_ranges_with_clusters(urg):
    e, p = urg
    angles = (np.arange(44, 726) - 384) * 2 * math.pi / 1024
    ranges = np.full(682, 3.0)
    ranges[100] = 0.5  # one close point: the cluster keeps the smallest valid value
    ranges[200:210] = np.inf
    e.set_scan(ranges, angles)
    exchange(p, scip.bm())
    (r,) = exchange(p, scip.gd(44, 725, 1))
    assert r.raw.size == 682 and r.raw[100] == 500 and np.all(r.raw[200:210] == 0)
    (r,) = exchange(p, scip.gd(44, 725, 4))
    assert r.raw.size == 171 and r.raw[25] == 500 and r.raw[0] == 3000
    (r,) = exchange(p, scip.gs(44, 725, 1))
    assert r.raw.size == 682 and r.raw[0] == 3000  # 2-character encoding


def test_urg_md_stream_counts_down_at_10hz(urg):
    e, p = urg
    e.set_scan(np.full(683, 2.0), np.linspace(-2.1, 2.1, 683))
    events = exchange(p, scip.md(44, 725, 1, 0, 3, tag="t1"), replies=4)
    assert events[0].status == "00"
    scans = [ev for ev in events[1:] if isinstance(ev, scip.ScanReply)]
    assert [s.remaining for s in scans] == [2, 1, 0] and all(s.status == "99" for s in scans)
    stamps = [s.timestamp_ms for s in scans]
    assert all(60 <= b - a <= 250 for a, b in zip(stamps, stamps[1:]))  # 10 Hz, loaded machine
    wait_for(lambda: e.stream_cmd is None and not e.laser_on)


# ----------------------------------------------------------------- gas

def test_gas_bridge_commands():
    e = GasBridgeEmulator()
    p = serial.Serial(e.path, 115200, timeout=0.05)
    try:
        parser = protocol.GasLineParser()
        p.write(b"STOP\n")
        time.sleep(0.1)
        p.reset_input_buffer()
        p.write(b"ID\nRATE 99\nRATE 25\nNOPE\n")
        evs = []
        end = time.monotonic() + 3.0
        while len(evs) < 4 and time.monotonic() < end:
            evs += parser.feed(p.read(4096))
        assert evs[0] == protocol.BridgeId("gas_bridge", e.FIRMWARE, 1, 10)
        assert evs[1:] == [protocol.Refused("bad rate"), protocol.Ack("RATE"), protocol.Refused("unknown command")]
        p.write(b"GO\n")
        evs = parser.feed(read_for(p, 0.5))
        samples = [x for x in evs if isinstance(x, protocol.GasSample)]
        assert len(samples) >= 4 and parser.bad_lines == 0 and parser.lost_samples == 0
        gaps = np.diff([x.device_ms for x in samples])
        assert 25 <= np.median(gaps) <= 60  # RATE 25 took effect: one every 40 ms
    finally:
        p.close()
        e.close()


# ----------------------------------------------------------------- EmulatedRobot

def test_emulated_robot_sync_turns_world_motion_into_devices():
    world = World({"arena": {"width_m": 6.0, "height_m": 6.0}, "plume": {"source_xy": [1.0, 3.0]}}, seed=0)
    world.add_robot("r1", (3.0, 3.0, 0.5))
    em = EmulatedRobot(world, "r1")
    try:
        assert set(em.ports) == {"roomba", "urg", "gas"}
        cfg = driver_config(em)
        assert cfg["pose"]["initial"] == [3.0, 3.0, 0.5] and cfg["wind"]["source"] == "zenoh"
        assert em.command().v == 0.0
        em.roomba.mode = oi.Mode.SAFE
        em.roomba.right_mm_s, em.roomba.left_mm_s = 120, 80
        cmd = em.command()
        assert cmd.v == pytest.approx(0.1) and cmd.omega == pytest.approx(0.04 / 0.235)
        enc0 = list(em.roomba.enc)
        for _ in range(20):
            world.step({"r1": em.command()})
            em.sync()
        g = Geometry()
        dl = wrap_delta(em.roomba.enc[0], enc0[0]) * g.m_per_tick
        dr = wrap_delta(em.roomba.enc[1], enc0[1]) * g.m_per_tick
        pose = world.poses()["r1"]
        assert (dr - dl) / g.wheel_base_m == pytest.approx(pose[2] - 0.5, abs=2 * g.m_per_tick / g.wheel_base_m)
        assert 0.5 * (dl + dr) == pytest.approx(np.hypot(*(pose[:2] - [3.0, 3.0])), rel=0.02)
        truth = world.observe("r1")
        ahead = np.argmin(np.abs(truth.range_angles))
        assert em.urg.raw_mm[384] == pytest.approx(round(truth.ranges[ahead] * 1000), abs=1)
    finally:
        em.close()


def test_emulated_robot_reports_bump_when_blocked():
    world = World({"arena": {"width_m": 6.0, "height_m": 6.0}, "plume": {"source_xy": [1.0, 3.0]}}, seed=0)
    world.add_robot("r1", (5.85, 3.0, 0.0))
    em = EmulatedRobot(world, "r1")
    try:
        em.roomba.mode = oi.Mode.FULL
        em.roomba.right_mm_s = em.roomba.left_mm_s = 100
        for _ in range(10):
            world.step({"r1": em.command()})
            em.sync()
        assert em.roomba.hazards["bump_left"] and em.bumps == 1
        assert world.poses()["r1"][0] <= 5.9 + 1e-9
    finally:
        em.close()
