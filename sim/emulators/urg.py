"""Hokuyo URG-04LX emulator speaking SCIP 2.0 on a pty (USB CDC-ACM: any line speed).

Scans come from `set_scan(ranges_m, angles_rad)` (robot frame), resampled onto the sensor's 1024
steps per turn: each step takes the nearest beam within half a step, no return (inf, beyond DMAX or
outside the given beams) becomes the error code 0. Handles SCIP2.0, QT, RS, VV, PP, II, BM, GD/GS,
MD/MS (10 Hz stream, remaining-scan counter, 99 status); anything else gets status 0E. With
`start_in_scip1=True` it answers as a SCIP 1.1 unit until switched.
"""

from __future__ import annotations

import math
import time

import numpy as np

from drivers.urg import scip
from sim.emulators.pty import PtyDevice

PP_INFO = {"MODL": "URG-04LX(Hokuyo Automatic Co.,Ltd.)", "DMIN": "20", "DMAX": "5600", "ARES": "1024",
           "AMIN": "44", "AMAX": "725", "AFRT": "384", "SCAN": "600"}
VV_INFO = {"VEND": "Hokuyo Automatic Co.,Ltd.", "PROD": "SOKUIKI Sensor URG-04LX",
           "FIRM": "3.4.03(17/Dec./2012)", "PROT": "SCIP 2.0", "SERI": "H0000001"}
STEPS = 769  # 0..768


class UrgEmulator(PtyDevice):
    name = "urg"
    tick_period_s = 0.01

    def __init__(self, link_dir=None, start_in_scip1: bool = False, serial_number: str = "H0000001"):
        self.scip2 = not start_in_scip1
        self.vv = dict(VV_INFO, SERI=serial_number)
        self.laser_on = False
        self.stream_cmd: scip.ScipCommand | None = None
        self.stream_left = 0  # 0 with an MD of 00 scans = forever
        self.stream_forever = False
        self.skip = 0
        self._frame = 0
        self._next_scan = 0.0
        self._t0 = time.monotonic()
        self._inbuf = bytearray()
        self.raw_mm = np.zeros(STEPS, dtype=np.int64)
        self.commands_seen: list[str] = []
        self.scans_sent = 0
        super().__init__(link_dir, baudrate=None)

    # ------------------------------------------------------------ world side
    def set_scan(self, ranges_m, angles_rad) -> None:
        r = np.asarray(ranges_m, dtype=float)
        a = np.asarray(angles_rad, dtype=float)
        step_angle = (np.arange(STEPS) - 384) * (2 * math.pi / 1024)
        raw = np.zeros(STEPS, dtype=np.int64)
        if r.size:
            order = np.argsort(a)
            a, r = a[order], r[order]
            idx = np.clip(np.searchsorted(a, step_angle), 1, max(len(a) - 1, 1))
            lo = np.clip(idx - 1, 0, len(a) - 1)
            hi = np.clip(idx, 0, len(a) - 1)
            pick = np.where(np.abs(a[hi] - step_angle) < np.abs(a[lo] - step_angle), hi, lo)
            spacing = float(np.median(np.diff(a))) if len(a) > 1 else 0.0
            tol = 0.5 * max(spacing, 2 * math.pi / 1024) + 1e-9
            near = np.abs(a[pick] - step_angle) <= tol
            mm = np.where(np.isfinite(r[pick]), np.round(r[pick] * 1000.0), 0)
            mm = np.where((mm >= 20) & (mm <= 5600), mm, 0)
            raw = np.where(near, mm, 0).astype(np.int64)
        raw[:44] = 0
        raw[726:] = 0
        with self._lock:
            self.raw_mm = raw

    # ------------------------------------------------------------ SCIP side
    def on_bytes(self, data: bytes) -> None:
        self._inbuf += data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
        while b"\n" in self._inbuf:
            line, _, rest = bytes(self._inbuf).partition(b"\n")
            self._inbuf = bytearray(rest)
            if line:
                self._command(line)

    def _stamp(self) -> int:
        return int((time.monotonic() - self._t0) * 1000) & 0xFFFFFF

    def _command(self, line: bytes) -> None:
        cmd = scip.parse_command(line)
        self.commands_seen.append(cmd.code)
        echo = cmd.raw
        if not self.scip2:
            if cmd.code == "SCIP2.0":
                self.scip2 = True
                self.write(scip.encode_status_reply(echo, "0"))
            else:
                self.write(echo.encode() + b"\nE\n\n")
            return
        code = cmd.code
        if code == "SCIP2.0":
            self.write(scip.encode_status_reply(echo, "0E"))
        elif code in ("QT", "RS"):
            self.stream_cmd = None
            self.laser_on = False
            self.write(scip.encode_status_reply(echo, "00"))
        elif code == "VV":
            self.write(scip.encode_info_reply(echo, self.vv))
        elif code == "PP":
            self.write(scip.encode_info_reply(echo, PP_INFO))
        elif code == "II":
            self.write(scip.encode_info_reply(echo, {
                "MODL": PP_INFO["MODL"], "LASR": "ON" if self.laser_on else "OFF", "SCSP": "600",
                "MESM": "Measuring by Scan", "SBPS": "USB only", "TIME": scip.encode_value(self._stamp(), 4).decode(),
                "STAT": "Sensor works well."}))
        elif code == "BM":
            self.write(scip.encode_status_reply(echo, "02" if self.laser_on else "00"))
            self.laser_on = True
        elif code in ("GD", "GS", "MD", "MS"):
            self._scan_command(cmd)
        else:
            self.write(scip.encode_status_reply(echo, "0E"))

    def _geometry(self, cmd):
        p = cmd.params
        need = 10 if cmd.code in ("GD", "GS") else 13
        if len(p) < need:
            return "0C", None
        for status, chunk in (("01", p[0:4]), ("02", p[4:8]), ("03", p[8:10])):
            if not chunk.isdigit():
                return status, None
        start, end, cluster = int(p[0:4]), int(p[4:8]), int(p[8:10])
        if end > 768 or start > 768:
            return "04", None
        if end < start:
            return "05", None
        if cmd.code in ("MD", "MS"):
            if not p[10].isdigit():
                return "06", None
            if not p[11:13].isdigit():
                return "07", None
        return "00", (start, end, cluster)

    def _values(self, start: int, end: int, cluster: int) -> np.ndarray:
        raw = self.raw_mm[start: end + 1]
        c = max(cluster, 1)
        n = math.ceil(raw.size / c)
        padded = np.full(n * c, 0, dtype=np.int64)
        padded[: raw.size] = raw
        groups = padded.reshape(n, c)
        valid = np.where(groups >= 20, groups, np.iinfo(np.int64).max)
        best = valid.min(axis=1)  # the smallest valid value of each cluster
        return np.where(best == np.iinfo(np.int64).max, groups[:, 0], best)

    def _scan_command(self, cmd) -> None:
        status, geo = self._geometry(cmd)
        if geo is None:
            self.write(scip.encode_status_reply(cmd.raw, status))
            return
        chars = 2 if cmd.code in ("GS", "MS") else 3
        if cmd.code in ("GD", "GS"):
            if not self.laser_on:
                self.write(scip.encode_status_reply(cmd.raw, "10"))
                return
            vals = np.minimum(self._values(*geo), (1 << (6 * chars)) - 1)
            self.write(scip.encode_data_reply(cmd.raw, vals, self._stamp(), "00", chars))
            return
        self.write(scip.encode_status_reply(cmd.raw, "00"))
        self.laser_on = True
        self.stream_cmd = cmd
        self.skip = int(cmd.params[10])
        count = int(cmd.params[11:13])
        self.stream_forever = count == 0
        self.stream_left = count
        self._frame = 0
        self._next_scan = time.monotonic() + 0.1

    def tick(self, now: float) -> None:
        cmd = self.stream_cmd
        if cmd is None or now < self._next_scan:
            return
        self._next_scan = max(self._next_scan + 0.1, now)  # 600 rpm: a scan every 100 ms
        self._frame += 1
        if (self._frame - 1) % (self.skip + 1):
            return
        geo = self._geometry(cmd)[1]
        chars = 2 if cmd.code == "MS" else 3
        vals = np.minimum(self._values(*geo), (1 << (6 * chars)) - 1)
        if not self.stream_forever:
            self.stream_left -= 1
        remaining = 0 if self.stream_forever else self.stream_left
        self.write(scip.encode_data_reply(scip.md_echo(cmd, remaining), vals, self._stamp(), "99", chars))
        self.scans_sent += 1
        if not self.stream_forever and self.stream_left <= 0:
            self.stream_cmd = None
            self.laser_on = False

    def on_unplug(self) -> None:
        self.stream_cmd = None
        self.laser_on = False
        self._inbuf.clear()
        self.scip2 = True
