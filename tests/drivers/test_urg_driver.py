"""URG ranger against the SCIP 2.0 emulator on a real pty: handshake, stale data, eq-16 ranges,
corruption, and a USB unplug followed by a replug."""

import math
import os
import time

import numpy as np
import pytest
import serial

from swarmd.driver import DriverFault
from drivers.urg import scip
from drivers.urg.ranger import UrgRanger
from sim.emulators.urg import UrgEmulator
from drivers_wait import wait_for

BEAMS = np.linspace(-2.09, 2.09, 683)




@pytest.fixture
def emu():
    e = UrgEmulator()
    ranges = 1.0 + 0.5 * np.cos(BEAMS)  # 1.5 m ahead, less to the sides
    ranges[:100] = np.inf  # nothing seen on the right
    e.set_scan(ranges, BEAMS)
    yield e
    e.close()


def test_handshake_from_scip1_reads_model_and_streams(tmp_path):
    e = UrgEmulator(start_in_scip1=True, serial_number="H1234567")
    e.set_scan(np.full(683, 2.0), BEAMS)
    u = UrgRanger(e.path)
    try:
        u.open()
        assert u.version["SERI"] == "H1234567" and u.params["MODL"].startswith("URG-04LX")
        assert (u.start, u.end) == (44, 725) and u.angles.size == 682
        assert u.angles[0] == pytest.approx(math.radians((44 - 384) * 360 / 1024))
        s = wait_for(u.latest)
        assert np.all(s.ranges == 2.0) and u.faults() == ()
        assert e.commands_seen[:3] == ["QT", "SCIP2.0", "QT"]
    finally:
        u.close()
        e.close()
    assert e.stream_cmd is None  # close sent QT


def test_ranges_are_metres_with_inf_for_no_return(emu):
    u = UrgRanger(emu.path, cluster=2)
    try:
        u.open()
        s = wait_for(u.latest)
        assert s.ranges.size == s.angles.size == 341
        ahead = np.argmin(np.abs(s.angles))
        assert s.ranges[ahead] == pytest.approx(1.5, abs=0.002)
        # the right-hand sector had no return: inf, never a short range
        assert np.all(np.isinf(s.ranges[s.angles < BEAMS[95]]))
        assert np.all(s.ranges[np.isfinite(s.ranges)] >= 0.02)
    finally:
        u.close()


def test_stale_stream_left_by_a_crashed_run_is_drained(emu):
    # A previous process started an endless MD and died without QT: scans pile up in the buffer.
    old = serial.Serial(emu.path, timeout=0.1)
    old.write(scip.md(44, 725, 1, 0, 0, tag="old"))
    wait_for(lambda: emu.scans_sent >= 3)
    old.close()
    assert emu.stream_cmd is not None
    u = UrgRanger(emu.path)
    try:
        u.open()
        s = wait_for(u.latest)
        assert s.ranges.size == 682 and u.faults() == ()
        assert emu.stream_cmd.tag == ""  # our stream, not the old one
    finally:
        u.close()


def test_corrupt_replies_are_dropped_and_stream_restarts(emu):
    u = UrgRanger(emu.path)
    try:
        u.open()
        wait_for(u.latest)
        for _ in range(3):
            emu.write(b"MD0044072501000\n99b\n0000\nGARBAGE\n\n")  # bad checksums
        wait_for(lambda: u.stream_restarts >= 1)
        t = time.monotonic()
        wait_for(lambda: u.latest().t > t)
        assert u.corrupt >= 3
    finally:
        u.close()


def test_usb_unplug_then_replug_reconnects(emu):
    u = UrgRanger(emu.path, stale_after_s=0.3)
    try:
        u.open()
        wait_for(u.latest)
        emu.unplug()
        wait_for(lambda: "serial:urg" in u.faults())
        assert "stale:urg" in wait_for(lambda: u.faults() if "stale:urg" in u.faults() else None)
        assert not os.path.exists(emu.path)
        emu.replug()
        wait_for(lambda: u.faults() == (), timeout=5.0)
        assert u.reconnects == 1 and u.latest().ranges.size == 682
    finally:
        u.close()


def test_grab_one_scan_with_gd(emu):
    u = UrgRanger(emu.path)
    try:
        u.transport.open()
        u.handshake()
        s = u.grab()
        assert s.ranges.size == 682 and np.isfinite(s.ranges).sum() > 500
    finally:
        u.close()


def test_silent_port_is_a_clear_fault():
    master, slave = os.openpty()
    u = UrgRanger(os.ttyname(slave), reply_timeout_s=0.2)
    try:
        with pytest.raises(DriverFault, match="no reply to SCIP2.0") as info:
            u.open()
        assert info.value.cause == "serial:urg"
    finally:
        u.close()
        os.close(master)
        os.close(slave)
