"""SerialDevice, the base of the threaded serial drivers, through its four drivers on real ptys:
a device absent or silent at start is reported missing and linked once it appears, the states
and faults it reports on the way, and a close() that stops a reader thread mid-handshake."""

import os
import threading

import numpy as np
import pytest

from drivers.gas.bridge import Channel, GasBridge
from drivers.roomba import oi
from drivers.roomba.base import RoombaBase
from drivers.urg.ranger import UrgRanger
from drivers.wind import SerialAnemometer
from sim.emulators.gas import GasBridgeEmulator
from sim.emulators.roomba import RoombaEmulator
from sim.emulators.urg import UrgEmulator
from drivers_wait import wait_for


def _readers(name):
    return [t for t in threading.enumerate() if t.name == f"{name}-reader" and t.is_alive()]


def _urg_emulator():
    e = UrgEmulator()
    beams = np.linspace(-2.09, 2.09, 683)
    e.set_scan(np.full(683, 1.5), beams)
    return e


@pytest.mark.parametrize("make_emu,make_dev", [
    (RoombaEmulator, lambda path: RoombaBase(path, stale_after_s=0.3)),
    (_urg_emulator, lambda path: UrgRanger(path, stale_after_s=0.3)),
    (GasBridgeEmulator, lambda path: GasBridge(path, [Channel("a")], rate_hz=20)),
], ids=["roomba", "urg", "gas"])
def test_absent_at_start_then_plugged_in(make_emu, make_dev):
    emu = make_emu()
    emu.unplug()  # not there when the robot boots
    dev = make_dev(emu.path)
    name = dev.name
    try:
        dev.open_retrying()  # never raises for a missing device
        assert dev.wait_attempted(5.0) is False
        assert dev.status() == "missing" and dev.faults() == (f"missing:{name}",)
        assert "no such device" in dev.last_error and dev.latest() is None
        emu.replug()
        wait_for(lambda: dev.status() == "ok", timeout=5.0)
        assert dev.faults() == () and dev.last_error == "" and dev.latest() is not None
        assert dev.connects == 1 and dev.reconnects == 0
        # then an unplug is a lost link (serial:), not a missing device, and it comes back
        emu.unplug()
        wait_for(lambda: dev.status() == "reconnecting")
        assert f"serial:{name}" in dev.faults() and f"missing:{name}" not in dev.faults()
        emu.replug()
        wait_for(lambda: dev.status() == "ok", timeout=5.0)
        assert dev.reconnects == 1
    finally:
        dev.close()
        emu.close()
    assert dev.status() == "closed" and not _readers(name)


def test_asleep_robot_is_missing_until_it_wakes_then_stopped_and_in_control():
    e = RoombaEmulator()
    e.asleep = True  # the port is there, the robot does not answer
    b = RoombaBase(e.path, probe_timeout_s=0.2)
    try:
        b.open_retrying()
        assert b.wait_attempted(5.0) is False
        assert b.status() == "missing" and "asleep or off" in b.last_error
        assert b.drive(0.2, 0.0) == (0, 0)  # no motion while missing
        e.asleep = False
        wait_for(lambda: b.status() == "ok", timeout=6.0)
        assert e.mode == oi.Mode.SAFE and e.right_mm_s == 0 and b.faults() == ()
        assert b.drive(0.1, 0.0) == (100, 100)
        wait_for(lambda: e.right_mm_s == 100)
    finally:
        b.close()
        e.close()


def test_close_during_a_failing_handshake_stops_the_reader_thread():
    # An asleep robot: each attempt probes three baud rates (several seconds of reads). close()
    # must not leave the reader thread behind, nor wait for the probe to run out.
    e = RoombaEmulator()
    e.asleep = True
    b = RoombaBase(e.path)
    try:
        b.open_retrying()
        wait_for(lambda: e.commands_seen == [] and _readers("roomba"))
    finally:
        b.close()
        e.close()
    assert not _readers("roomba") and b.status() == "closed"
    b.close()  # idempotent


def test_connected_but_silent_is_stale_not_missing():
    e = RoombaEmulator()
    b = RoombaBase(e.path, stale_after_s=0.2)
    try:
        b.open()
        wait_for(lambda: b.status() == "ok")
        e.streaming = False
        wait_for(lambda: b.status() == "stale")
        assert b.faults() == ("stale:roomba",) and b.age() > 0.2
    finally:
        b.close()
        e.close()


def _mwv(body: str) -> bytes:
    x = 0
    for ch in body.encode():
        x ^= ch
    return f"${body}*{x:02X}\r\n".encode()


def test_serial_anemometer_missing_at_start_then_plugged_in(tmp_path):
    link = tmp_path / "ttyWIND"  # like a udev by-id path: absent until the device is plugged in
    anem = SerialAnemometer(str(link), stale_after_s=0.5)
    master = slave = None
    try:
        anem.open_retrying()
        assert anem.wait_attempted(2.0) is False
        assert anem.faults() == ("missing:wind",) and anem.latest() is None
        master, slave = os.openpty()
        os.symlink(os.ttyname(slave), link)
        wait_for(lambda: anem.linked, timeout=3.0)
        os.write(master, _mwv("WIMWV,180.0,T,1.5,M,A"))
        wait_for(lambda: anem.faults() == ())
        assert anem.latest([0, 0, 0], [0, 0]) == pytest.approx([1.5, 0.0], abs=1e-9)
    finally:
        anem.close()
        for fd in (master, slave):
            if fd is not None:
                os.close(fd)


def test_a_device_failing_its_setup_is_missing_with_the_reason_and_retried():
    emu = GasBridgeEmulator()  # one channel
    bridge = GasBridge(emu.path, [Channel("a"), Channel("b")])  # the config names two
    try:
        bridge.open_retrying()
        assert bridge.wait_attempted(5.0) is False
        assert bridge.faults() == ("missing:gas",) and "has 1 channels, config names 2" in bridge.last_error
        wait_for(lambda: bridge.attempts >= 2, timeout=3.0)  # tried again after the back-off
        assert bridge.status() == "missing" and bridge.connects == 0
    finally:
        bridge.close()
        emu.close()
