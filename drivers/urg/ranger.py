"""URG-04LX ranger as a device: clean handshake, MD streaming read by the SerialDevice reader
thread, reconnect, and identification for bring-up.

setup(): QT and drain whatever an earlier run left streaming, switch to SCIP 2.0 (a 0E answer
means it already is), QT again and check its echo, read VV and PP (the model parameters are read,
not assumed), then start `MD` for continuous 10 Hz scans. Every scan becomes the M range readings
of eq 16: metres in the robot frame, np.inf for no return (codes below DMIN, or beyond DMAX).
After a read error (USB unplug) the device reports "serial:urg", polls for the port path to come
back (use a udev by-id path) and runs the full setup again. Three corrupt replies in a row
restart the stream (QT, drain, MD).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

import numpy as np

from swarmd.errors import DriverFault
from drivers.device import SerialDevice
from drivers.urg import scip


@dataclass
class Scan:
    t: float  # host monotonic time of arrival
    timestamp_ms: int  # sensor clock
    ranges: np.ndarray  # (M,) m, inf = no return
    angles: np.ndarray  # (M,) rad, robot frame


@dataclass(frozen=True)
class UrgIdentity:
    """What `identify()` read from the sensor (the `urg` part of `swarm probe`): VV, PP and a
    summary of one GD scan."""

    port: str
    model: str
    firmware: str
    serial: str
    protocol: str
    params: dict
    steps: int
    valid_returns: int
    min_range_m: float | None
    max_range_m: float | None
    fov_deg: float

    def as_dict(self) -> dict:
        return asdict(self)


class UrgRanger(SerialDevice):
    def __init__(self, port: str, start_step: int | None = None, end_step: int | None = None,
                 cluster: int = 1, mount_yaw_rad: float = 0.0, stale_after_s: float = 0.5,
                 baudrate: int = 19200, reply_timeout_s: float = 1.0):
        super().__init__(port, "urg", baudrate, stale_after_s)
        self.req_start, self.req_end, self.cluster = start_step, end_step, cluster
        self.mount_yaw = mount_yaw_rad
        self.reply_timeout_s = reply_timeout_s
        self.conn = scip.ScipConnection()
        self.version: dict = {}
        self.params: dict = {}
        self.angles = np.zeros(0)
        self.dmin_mm, self.dmax_mm = scip.DMIN_MM, 5600
        self._bad_in_a_row = 0
        self.corrupt = 0
        self.stale_replies = 0
        self.stream_restarts = 0

    # ------------------------------------------------------------ request/reply
    def _exchange(self, line: bytes, timeout: float | None = None):
        """Send one command and return its matching reply; late replies to others are dropped."""
        self.transport.write(self.conn.send(line))
        end = time.monotonic() + (timeout or self.reply_timeout_s)
        while time.monotonic() < end:
            for ev in self.conn.receive(self.transport.read()):
                if isinstance(ev, scip.StaleReply):
                    self.stale_replies += 1
                elif isinstance(ev, scip.CorruptReply):
                    self.corrupt += 1
                elif ev.echo.raw == scip.Echo.parse(line.rstrip(b"\n")).raw:
                    return ev
        raise DriverFault("serial:urg", f"no reply to {line.strip().decode()} from {self.port} within "
                          f"{timeout or self.reply_timeout_s:g} s: is it a URG on SCIP 2.0 (firmware 3.x)?")

    def _quiet(self) -> None:
        """Stop any stream left running and throw away what it sent."""
        self.transport.write(scip.qt())
        self.transport.drain(quiet_s=0.25, max_s=3.0)
        self.conn = scip.ScipConnection()

    def handshake(self) -> None:
        """QT and drain, SCIP2.0, QT, VV, PP: the sensor is quiet and its scan geometry known."""
        self._quiet()
        reply = self._exchange(scip.scip2())
        if reply.status not in ("0", "0E", "00"):
            raise DriverFault("urg", f"SCIP2.0 refused with status {reply.status!r}: update the firmware")
        qt = self._exchange(scip.qt())
        scip.check_status(qt)
        self.version = self._exchange(scip.vv()).info
        self.params = self._exchange(scip.pp()).info
        p = self.params
        try:
            self.dmin_mm, self.dmax_mm = int(p["DMIN"]), int(p["DMAX"])
            ares, amin, amax, afrt = int(p["ARES"]), int(p["AMIN"]), int(p["AMAX"]), int(p["AFRT"])
        except (KeyError, ValueError):
            raise DriverFault("urg", f"PP reply lacks the scan geometry: {p}") from None
        self.start = max(amin, self.req_start if self.req_start is not None else amin)
        self.end = min(amax, self.req_end if self.req_end is not None else amax)
        self.angles = scip.step_angles(self.start, self.end, self.cluster, ares, afrt) + self.mount_yaw
        self.angles = np.arctan2(np.sin(self.angles), np.cos(self.angles))
        self.scan_period_s = 60.0 / float(p.get("SCAN", "600") or 600)

    def start_stream(self) -> None:
        ack = self._exchange(scip.md(self.start, self.end, self.cluster, 0, 0))
        scip.check_status(ack)

    def on_link(self) -> None:
        self.conn = scip.ScipConnection()
        self._bad_in_a_row = 0

    def setup(self) -> None:
        self.handshake()
        self.start_stream()

    def grab(self) -> Scan:
        """One scan on demand (bring-up, no stream running): BM then GD."""
        scip.check_status(self._exchange(scip.bm()))
        reply = self._exchange(scip.gd(self.start, self.end, self.cluster))
        scip.check_status(reply)
        return self._to_scan(reply, time.monotonic())

    def identify(self) -> UrgIdentity:
        """Open the port, handshake, take one GD scan, QT, close. Raises DriverFault with what to check."""
        if self._running:
            raise DriverFault("urg", "identify() needs the port to itself (close() the device first)")
        self.transport.open()
        try:
            self.handshake()
            scan = self.grab()
        finally:
            self.close()  # QT, then the port
        finite = scan.ranges[np.isfinite(scan.ranges)]
        v = self.version
        return UrgIdentity(
            port=self.port, model=self.params.get("MODL", ""), firmware=v.get("FIRM", ""),
            serial=v.get("SERI", ""), protocol=v.get("PROT", ""), params=dict(self.params),
            steps=int(scan.ranges.size), valid_returns=int(finite.size),
            min_range_m=round(float(finite.min()), 3) if finite.size else None,
            max_range_m=round(float(finite.max()), 3) if finite.size else None,
            fov_deg=round(fov_deg(scan.angles), 1))

    # ------------------------------------------------------------ reading
    def _to_scan(self, reply: scip.ScanReply, now: float) -> Scan:
        r = scip.ranges_m(reply.raw, self.dmin_mm)
        r = np.where(r > self.dmax_mm / 1000.0, np.inf, r)
        return Scan(now, reply.timestamp_ms, r, self.angles)

    def on_data(self, data: bytes, now: float) -> None:
        for ev in self.conn.receive(data):
            if isinstance(ev, scip.ScanReply) and ev.ok and ev.raw.size == self.angles.size:
                self.publish(self._to_scan(ev, now), now)
                self._bad_in_a_row = 0
            elif isinstance(ev, scip.CorruptReply):
                self.corrupt += 1
                self._bad_in_a_row += 1
            elif isinstance(ev, scip.StaleReply):
                self.stale_replies += 1
        if self._bad_in_a_row >= 3 or (self.conn.stream is None and self.conn.pending is None):
            self.stream_restarts += 1
            self._bad_in_a_row = 0
            self._quiet()
            self.start_stream()

    def goodbye(self) -> None:
        self.transport.write(scip.qt())


def fov_deg(angles: np.ndarray) -> float:
    return math.degrees(float(angles.max() - angles.min())) if angles.size else 0.0
