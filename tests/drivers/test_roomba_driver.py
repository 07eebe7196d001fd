"""Roomba base driver against the OI emulator on a real pty: baud probing, odometry with 16-bit
wrap both ways, Drive Direct limits, safety stops, mode monitoring, unplug and replug."""

import math
import errno

import serial
import time

import pytest

from swarmd.driver import DriverFault
from drivers.roomba import oi
from drivers.roomba.base import RoombaBase
from drivers.roomba.odometry import EncoderOdometry, Geometry, wheel_speeds, wrap_delta
from drivers.transport import explain_open_error
from sim.emulators.roomba import RoombaEmulator
from drivers_wait import wait_for




# ----------------------------------------------------------------- odometry (pure)

@pytest.mark.parametrize("prev,cur,delta", [
    (32760, -32766, 10),  # signed read, forwards across +32767 -> -32768
    (-32766, 32760, -10),  # backwards across the same point
    (65530, 4, 10),  # unsigned read, forwards across 65535 -> 0
    (4, 65530, -10),  # backwards
    (100, 90, -10), (0, 0, 0),
])
def test_wrap_delta_both_directions_signed_and_unsigned(prev, cur, delta):
    assert wrap_delta(cur, prev) == delta


def test_odometry_straight_through_a_wrap_and_back():
    g = Geometry()
    odo = EncoderOdometry(g)
    counts = 32000
    odo.update(counts, counts)
    for _ in range(300):  # 300 x 10 ticks forwards, crossing the wrap
        counts = ((counts + 10 + 32768) % 65536) - 32768
        odo.update(counts, counts)
    assert odo.pose[0] == pytest.approx(3000 * g.m_per_tick, rel=1e-9)
    for _ in range(300):  # and the same back (commanded reverse: counts go down)
        counts = ((counts - 10 + 32768) % 65536) - 32768
        odo.update(counts, counts)
    assert odo.pose[:2] == pytest.approx([0.0, 0.0], abs=1e-9)


def test_odometry_spin_in_place_uses_wheel_base():
    g = Geometry(wheel_base_m=0.235, ticks_per_rev=508.8, wheel_diameter_m=0.072)
    odo = EncoderOdometry(g)
    odo.update(0, 0)
    quarter = (math.pi / 2) * g.wheel_base_m / 2 / g.m_per_tick  # ticks per wheel for 90 deg
    odo.update(-round(quarter), round(quarter))
    assert odo.pose[2] == pytest.approx(math.pi / 2, abs=2 * g.m_per_tick / g.wheel_base_m)
    assert odo.pose[:2] == pytest.approx([0, 0], abs=1e-9)


def test_wheel_speed_clipping_keeps_curvature():
    left, right = wheel_speeds(1.0, 2.0, 0.235, 0.3)
    assert max(abs(left), abs(right)) == pytest.approx(0.3)
    assert (right - left) / 0.235 / ((left + right) / 2) == pytest.approx(2.0)


# ----------------------------------------------------------------- over a pty

@pytest.fixture
def emu():
    e = RoombaEmulator()
    yield e
    e.close()


@pytest.fixture
def base(emu):
    b = RoombaBase(emu.path, v_max_mps=0.3, stale_after_s=0.3)
    b.open()
    wait_for(lambda: b.state().frames > 2)
    yield b
    b.close()


@pytest.mark.parametrize("rate", [115200, 57600, 19200])
def test_baud_probe_finds_the_robot(rate):
    e = RoombaEmulator(baudrate=rate)
    b = RoombaBase(e.path)
    try:
        b.open()
        assert b.baud == rate and b.probe_info["baud"] == rate
        assert b.probe_info["voltage_v"] == pytest.approx(16.1)
        wait_for(lambda: b.state().frames > 0)
        assert e.mode == oi.Mode.SAFE and e.dropped_wrong_baud >= (0 if rate == 115200 else 1)
    finally:
        b.close()
        e.close()


def test_asleep_robot_gives_a_clear_error():
    e = RoombaEmulator()
    e.asleep = True
    b = RoombaBase(e.path, probe_timeout_s=0.2)
    try:
        with pytest.raises(DriverFault, match="asleep or off") as info:
            b.open()
        assert info.value.cause == "serial:roomba" and "115200, 57600, 19200" in str(info.value)
    finally:
        b.close()
        e.close()


def test_open_errors_are_explained(tmp_path):
    # The exception pyserial raises for a port the user may not open (as root we cannot provoke it).
    exc = serial.SerialException(errno.EACCES, "could not open port /dev/ttyUSB0: [Errno 13] Permission denied")
    assert "dialout" in explain_open_error("/dev/ttyUSB0", exc)
    with pytest.raises(DriverFault, match="no such device") as info:
        RoombaBase(str(tmp_path / "ttyGONE")).open()
    assert info.value.cause == "serial:roomba"


def test_drive_direct_is_right_wheel_first_and_clipped(emu, base):
    right, left = base.drive(1.0, 1.0)  # far above v_max: scaled to 0.3 m/s on the faster wheel
    assert right == 300 and 0 < left < right
    wait_for(lambda: emu.right_mm_s == 300)
    assert emu.left_mm_s == left
    v, omega = emu.body_command()
    assert omega / v == pytest.approx(1.0, rel=0.02)  # curvature kept


def test_odometry_through_the_emulator_wraps_both_ways(emu, base):
    g = base.geometry
    emu.enc = [32700, 32700]  # start just below the wrap
    time.sleep(0.05)
    start = base.state().pose.copy()
    base.drive(0.2, 0.0)
    wait_for(lambda: emu.right_mm_s > 0)
    for _ in range(50):  # 0.5 m forwards in 1 cm steps while frames stream
        emu.advance(0.01, 0.01)
        time.sleep(0.004)
    assert emu.enc[0] < 0  # the counter wrapped
    wait_for(lambda: abs(base.state().pose[0] - start[0] - 0.5) <= 2 * g.m_per_tick)
    base.drive(-0.2, 0.0)
    wait_for(lambda: emu.right_mm_s < 0)
    for _ in range(50):
        emu.advance(0.01, 0.01)
        time.sleep(0.004)
    assert emu.enc[0] > 0  # wrapped back
    wait_for(lambda: abs(base.state().pose[0] - start[0]) <= 2 * g.m_per_tick)


def test_bump_stops_the_wheels_at_once_and_allows_only_backing_away(emu, base):
    base.drive(0.25, 0.0)
    wait_for(lambda: emu.right_mm_s == 250)
    emu.set_hazards(bump_left=True)
    # No act() call in between: the reader thread itself stopped the wheels.
    wait_for(lambda: emu.right_mm_s == 0 and emu.left_mm_s == 0, timeout=0.5)
    assert base.state().faults == ("bump",) and base.safety_stops == 1
    assert base.drive(0.2, 0.0) == (0, 0)  # pushing on is refused
    assert base.drive(-0.1, 0.0) == (-100, -100)
    wait_for(lambda: emu.right_mm_s == -100)
    emu.set_hazards(bump_left=False)
    wait_for(lambda: base.state().faults == ())
    assert base.drive(0.1, 0.0) == (100, 100)


def test_cliff_in_safe_mode_drops_mode_then_driver_restores_it(emu, base):
    base.drive(0.2, 0.0)
    wait_for(lambda: emu.right_mm_s == 200)
    emu.set_hazards(cliff_front_left=True)
    wait_for(lambda: set(base.state().faults) == {"cliff", "mode_lost"})
    assert emu.mode == oi.Mode.PASSIVE and base.drive(0.2, 0.0) == (0, 0)
    emu.set_hazards(cliff_front_left=False)
    wait_for(lambda: emu.mode == oi.Mode.SAFE, timeout=2.5)  # the driver re-sent Safe
    wait_for(lambda: base.state().faults == ())


def test_wheel_drop_is_reported():
    e = RoombaEmulator()
    b = RoombaBase(e.path, mode="full")
    try:
        b.open()
        wait_for(lambda: e.mode == oi.Mode.FULL and b.state().frames > 0)
        e.set_hazards(wheel_drop_right=True)  # Full mode: the robot keeps the mode
        wait_for(lambda: b.state().faults == ("wheel_drop",))
    finally:
        b.close()
        e.close()


def test_mode_reported_one_too_high_is_corrected():
    e = RoombaEmulator(mode_report_offset=1)  # the Roomba 6xx bug
    b = RoombaBase(e.path, mode_report_offset=1)
    try:
        b.open()
        wait_for(lambda: b.state().frames > 2)
        assert b.state().mode == oi.Mode.SAFE and b.state().faults == ()
    finally:
        b.close()
        e.close()


def test_stale_stream_is_a_fault(emu, base):
    emu.streaming = False
    wait_for(lambda: "stale:roomba" in base.state().faults)


def test_unplug_is_a_serial_fault_and_replug_resumes(emu, base):
    base.drive(0.1, 0.0)
    emu.unplug()
    wait_for(lambda: "serial:roomba" in base.state().faults)
    emu.replug()
    wait_for(lambda: base.state().faults == (), timeout=4.0)
    assert emu.mode == oi.Mode.SAFE and emu.right_mm_s == 0  # back in control, wheels stopped


def test_close_leaves_the_robot_passive_and_quiet(emu):
    b = RoombaBase(emu.path)
    b.open()
    wait_for(lambda: emu.frames_sent > 2)
    b.drive(0.2, 0.0)
    b.close()
    wait_for(lambda: emu.mode == oi.Mode.PASSIVE and not emu.streaming)
    assert emu.right_mm_s == 0
    b.close()  # idempotent
