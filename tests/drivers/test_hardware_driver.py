"""HardwareDriver composed from config, run against the sim World behind the device emulators
(real ptys) with wind and pose corrections on a real loopback Zenoh session."""

import math
import os
import time

import numpy as np
import pytest
import zenoh

from swarmd.driver import Command, STOP
from drivers.hardware import HardwareDriver, validate_config
from drivers.pose import PoseEstimator, compose, inverse
from drivers.wind import SerialAnemometer, mwv_to_world, parse_mwv
from sim.emulators import EmulatedRobot, driver_config
from sim.emulators.realtime import RealtimeLoop
from sim.world import World
from swarmd.errors import ConfigError
from swarmd.zenoh_config import free_tcp_port, loopback_settings, to_zenoh_config
from drivers_wait import wait_for

SWARM = "hw"




# ----------------------------------------------------------------- config

@pytest.mark.parametrize("cfg,field", [
    ({}, "driver.roomba"),
    ({"roomba": {"port": ""}}, "driver.roomba.port"),
    ({"roomba": {"port": "/dev/x", "baud": 1234}}, "driver.roomba.baud"),
    ({"roomba": {"port": "/dev/x", "v_max_mps": 2.0}}, "driver.roomba.v_max_mps"),
    ({"roomba": {"port": "/dev/x", "mode": "passive"}}, "driver.roomba.mode"),
    ({"roomba": {"port": "/dev/x"}, "gas": {"port": "/dev/g", "channels": [{"name": "a", "model": "x"}]}},
     "driver.gas.channels[0].model"),
    ({"roomba": {"port": "/dev/x"}, "wind": {"source": "serial"}}, "driver.wind.port"),
    ({"roomba": {"port": "/dev/x"}, "urg": {"port": "/dev/u", "start_step": 500, "end_step": 100}},
     "driver.urg.end_step"),
    ({"roomba": {"port": "/dev/x"}, "colour": "red"}, "driver.colour"),
])
def test_config_errors_name_the_field(cfg, field):
    with pytest.raises(ConfigError) as info:
        validate_config(cfg)
    assert info.value.field == field
    assert str(info.value).startswith(f"{field}=")


def test_zenoh_sources_need_a_session():
    with pytest.raises(ConfigError, match="driver.wind.source"):
        HardwareDriver({"roomba": {"port": "/dev/x"}})


def test_without_an_initial_pose_the_robot_waits_for_a_fix():
    drv = HardwareDriver({"roomba": {"port": "/dev/x"}, "wind": {"source": "fixed"}})
    assert drv.pose.faults() == ("no_pose_fix",) and drv.pose.label == "odometry:none"
    with pytest.raises(ConfigError, match="pose_fix.pose"):
        drv.apply_pose_fix([1.0, math.nan, 0.0])
    drv.apply_pose_fix([1.0, 2.0, 0.5])
    assert drv.pose.faults() == () and drv.pose.label == "odometry:fix"


# ----------------------------------------------------------------- pure helpers

def test_pose_fix_composes_onto_odometry():
    est = PoseEstimator(initial=(1.0, 2.0, math.pi / 2))
    assert est.world_pose([1.0, 0.0, 0.0]) == pytest.approx([1.0, 3.0, math.pi / 2])
    est.apply_fix([5.0, 5.0, 0.0])  # at odometry [1, 0, 0] the robot is really at (5, 5), facing +x
    assert est.world_pose([1.0, 0.0, 0.0]) == pytest.approx([5.0, 5.0, 0.0])
    assert est.world_pose([2.0, 0.0, 0.0]) == pytest.approx([6.0, 5.0, 0.0])
    a = np.array([0.3, -1.2, 2.0])
    assert compose(a, inverse(a)) == pytest.approx([0, 0, 0], abs=1e-12)


def test_mwv_sentences_and_world_frame():
    body = "WIMWV,090.0,R,2.0,M,A"
    x = 0
    for ch in body.encode():
        x ^= ch
    line = f"${body}*{x:02X}\r\n".encode()
    assert parse_mwv(line) == (90.0, "R", 2.0)
    # Wind from the robot's right (90 deg clockwise from the bow), robot facing +x at rest:
    # the air moves towards +y.
    assert mwv_to_world(90.0, "R", 2.0, [0, 0, 0], [0, 0]) == pytest.approx([0.0, 2.0], abs=1e-12)
    # Driving at 0.5 m/s into still air gives an apparent 0.5 m/s head wind: true air is still.
    assert mwv_to_world(0.0, "R", 0.5, [0, 0, 0], [0.5, 0]) == pytest.approx([0, 0], abs=1e-12)
    for bad in (line.replace(b"A*", b"V*"), line[:-4] + b"00\r\n", b"$GPGGA,1,2*00", b"junk"):
        with pytest.raises(ValueError):
            parse_mwv(bad)


def test_serial_anemometer_on_a_pty_counts_bad_sentences():
    master, slave = os.openpty()
    anem = SerialAnemometer(os.ttyname(slave), stale_after_s=0.5)
    try:
        anem.open()
        assert anem.faults() == ("stale:wind",)
        body = "WIMWV,180.0,T,1.5,M,A"
        x = 0
        for ch in body.encode():
            x ^= ch
        os.write(master, b"$WIMWV,1,R,1,M,A*00\r\n" + f"${body}*{x:02X}\r\n".encode())
        wait_for(lambda: anem.faults() == ())
        # from behind (180 deg): the air moves the way the robot faces (+y here)
        assert anem.latest([0, 0, math.pi / 2], [0, 0]) == pytest.approx([0.0, 1.5], abs=1e-9)
        assert anem.bad_sentences == 1
    finally:
        anem.close()
        os.close(master)
        os.close(slave)


# ----------------------------------------------------------------- the rig

class Rig:
    """World + one emulated robot stepped in real time (the sim server's job), wind on Zenoh."""

    def __init__(self, pose, world_cfg=None, wind=True):
        cfg = world_cfg or {"arena": {"width_m": 8.0, "height_m": 6.0}, "plume": {"source_xy": [1.0, 3.0]}}
        self.world = World(cfg, seed=3)
        self.world.add_robot("r1", pose)
        self.em = EmulatedRobot(self.world, "r1")
        port = free_tcp_port()
        self.pub_session = zenoh.open(to_zenoh_config(loopback_settings(listen=[f"tcp/127.0.0.1:{port}"])))
        self.session = zenoh.open(to_zenoh_config(loopback_settings(connect=[f"tcp/127.0.0.1:{port}"])))
        self.loop = RealtimeLoop(self.world, {"r1": self.em}, self.pub_session if wind else None, SWARM).start()

    def driver(self, **overrides):
        cfg = driver_config(self.em)
        cfg.update(overrides)
        return HardwareDriver(cfg, self.session, SWARM, "r1")

    def close(self):
        self.loop.stop()
        self.em.close()
        self.session.close()
        self.pub_session.close()


@pytest.fixture
def rig():
    r = Rig((4.0, 3.0, 0.0))
    yield r
    r.close()


def test_driver_config_points_at_the_emulator_ports(rig):
    cfg = validate_config(driver_config(rig.em))
    assert cfg.roomba.port == rig.em.ports["roomba"] and cfg.urg.port == rig.em.ports["urg"]
    assert [c.name for c in cfg.gas.channels] == ["tgs2620", "mics5521"]
    assert cfg.pose.initial == (4.0, 3.0, 0.0)


def test_observe_and_drive_through_the_real_drivers(rig):
    drv = rig.driver()
    drv.open()
    try:
        obs = wait_for(lambda: (o := drv.observe(1.0)) and not o.faults and o)
        assert obs.pose == pytest.approx([4.0, 3.0, 0.0], abs=1e-6)
        assert obs.wind == pytest.approx([1.0, 0.0])  # default world wind, from Zenoh
        assert obs.ranges.size == obs.range_angles.size == 682
        truth = rig.world.observe("r1")
        ahead = np.argmin(np.abs(obs.range_angles))
        k = np.argmin(np.abs(truth.range_angles))
        assert obs.ranges[ahead] == pytest.approx(truth.ranges[k], abs=0.01)  # wall 4 m ahead
        assert obs.extra["voltage_v"] == pytest.approx(16.1) and obs.extra["oi_mode"] == 2
        t0 = time.monotonic()
        while time.monotonic() - t0 < 8.0 and np.hypot(*(rig.world.poses()["r1"][:2] - [4.0, 3.0])) < 0.15:
            drv.act(Command(0.2, 0.3))
            obs = drv.observe(1.0)
        drv.act(STOP)
        wait_for(lambda: rig.em.command() == Command(0.0, 0.0) and abs(rig.world.observe("r1").velocity[0]) < 1e-9)
        time.sleep(0.1)  # a few stream frames after the last world step
        obs = drv.observe(1.0)
        true_pose = rig.world.poses()["r1"]
        assert np.hypot(*(true_pose[:2] - [4.0, 3.0])) >= 0.15
        # odometry from the emulated encoder counts tracks the world within a few ticks
        assert obs.pose[:2] == pytest.approx(true_pose[:2], abs=0.01)
        assert obs.pose[2] == pytest.approx(true_pose[2], abs=0.02)
        assert obs.faults == ()
    finally:
        drv.close()
    assert rig.em.command() == Command(0.0, 0.0)


def test_bump_stops_the_wheels_and_is_reported():
    rig = Rig((7.8, 3.0, 0.0))  # 0.1 m from touching the east wall, facing it
    drv = rig.driver()
    try:
        drv.open()
        wait_for(lambda: not drv.observe(1.0).faults)
        seen = set()
        t0 = time.monotonic()
        while time.monotonic() - t0 < 4.0 and "bump" not in seen:
            drv.act(Command(0.25, 0.0))
            seen.update(drv.observe(1.0).faults)
        assert "bump" in seen and rig.em.bumps >= 1
        assert drv.base.safety_stops >= 1
        assert rig.world.poses()["r1"][0] < 8.0 - 0.1 + 1e-9  # never through the wall
    finally:
        drv.close()
        rig.close()


def test_stale_wind_stops_the_robot():
    rig = Rig((4.0, 3.0, 0.0), wind=False)
    drv = rig.driver()
    try:
        drv.open()
        obs = drv.observe(1.0)
        assert "stale:wind" in obs.faults
        drv.act(Command(0.2, 0.0))
        time.sleep(0.2)
        assert rig.em.command() == Command(0.0, 0.0)
    finally:
        drv.close()
        rig.close()


def test_gas_detection_in_the_plume():
    rig = Rig((2.0, 3.0, 0.0))  # 1 m downwind of the source, on the plume axis
    drv = rig.driver()
    try:
        drv.open()
        obs = wait_for(lambda: (o := drv.observe(1.0)) and o.detection and o, timeout=4.0)
        assert obs.gas > 0.3 and min(obs.extra["gas_rs_r0"]) < 0.75
    finally:
        drv.close()
        rig.close()


def test_pose_fix_restarts_odometry_and_no_pose_refuses_to_move(rig):
    """(Pose fixes reach the driver through the agent: tests/swarmd/test_agent_protocol2.py)"""
    drv = rig.driver(pose={"source": "odometry"})  # no initial pose
    drv.open()
    try:
        obs = wait_for(lambda: (o := drv.observe(1.0)) and o.faults == ("no_pose_fix",) and o)
        drv.act(Command(0.2, 0.0))
        time.sleep(0.1)
        assert rig.em.roomba.left_mm_s == rig.em.roomba.right_mm_s == 0  # refused: no pose
        drv.apply_pose_fix([4.5, 3.5, 0.1])
        obs = wait_for(lambda: (o := drv.observe(1.0)) and not o.faults and o)
        assert obs.pose == pytest.approx([4.5, 3.5, 0.1], abs=0.01)
        assert drv.pose.fixes == 1 and drv.pose.label == "odometry:fix"
    finally:
        drv.close()


# ----------------------------------------------------------------- devices missing at boot

def test_boot_with_the_roomba_unplugged_then_plugged_in(rig):
    """The deployment-day case: open() does not fail, every observation names the missing base,
    the wheels stay stopped, and once the base is plugged in the fault clears and it drives."""
    rig.em.roomba.unplug()
    drv = rig.driver()
    try:
        drv.open()
        obs = drv.observe(1.0)
        assert "missing:roomba" in obs.faults
        assert obs.pose == pytest.approx([4.0, 3.0, 0.0])  # the configured start, held
        h = drv.health()
        assert h["devices"]["roomba"] == "missing" and h["battery"] is None
        assert "no such device" in h["errors"]["roomba"] and h["pose_source"] == "odometry:initial"
        assert h["devices"]["urg"] in ("ok", "stale") and h["devices"]["gas"] in ("ok", "stale")
        drv.act(Command(0.2, 0.0))  # refused: nothing to drive, nothing written
        rig.em.roomba.replug()
        obs = wait_for(lambda: (o := drv.observe(1.0)) and not o.faults and o, timeout=6.0)
        assert rig.em.roomba.right_mm_s == 0  # linked with the wheels stopped
        h = drv.health()
        assert h["devices"] == {"roomba": "ok", "urg": "ok", "gas": "ok", "wind": "ok"} and h["errors"] == {}
        bat = h["battery"]
        assert bat["voltage_v"] == pytest.approx(16.1) and (bat["charge_mah"], bat["capacity_mah"]) == (2400, 2696)
        assert bat["percent"] == pytest.approx(89.0)
        drv.act(Command(0.2, 0.0))
        wait_for(lambda: rig.em.roomba.right_mm_s == 200)
        drv.act(STOP)
    finally:
        drv.close()
    assert rig.em.command() == Command(0.0, 0.0)


def test_boot_with_laser_and_gas_missing_then_data_flows(rig):
    rig.em.urg.unplug()
    rig.em.gas.unplug()
    drv = rig.driver()
    try:
        drv.open()
        obs = drv.observe(1.0)
        assert {"missing:urg", "missing:gas"} <= set(obs.faults)
        assert obs.ranges.size == 0 and obs.gas == 0.0
        assert drv.health()["devices"]["urg"] == "missing"
        rig.em.urg.replug()
        rig.em.gas.replug()
        obs = wait_for(lambda: (o := drv.observe(1.0)) and not o.faults and o, timeout=6.0)
        assert obs.ranges.size == 682 and "gas_rs_ohm" in obs.extra
        assert drv.health()["devices"] == {"roomba": "ok", "urg": "ok", "gas": "ok", "wind": "ok"}
    finally:
        drv.close()
