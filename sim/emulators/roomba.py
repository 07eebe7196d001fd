"""Roomba / Create 2 emulator: speaks the Open Interface on a pty.

It keeps the OI mode (Off until Start), takes Drive / Drive Direct only in Safe and Full, answers
Sensors and Query List, streams frames every 15 ms, prints the banner on Reset, and only hears
bytes sent at its baud rate. Motion comes from outside: `advance(d_left, d_right)` adds wheel
travel (metres) to the 16-bit encoder counters, and `set_hazards()` sets bumps, cliffs and wheel
drops; in Safe mode a cliff or wheel drop stops the wheels and drops to Passive, as the robot does.
"""

from __future__ import annotations

import math

from drivers.roomba import oi
from drivers.roomba.odometry import Geometry, body_speeds
from drivers.roomba.packets import encode_reply
from drivers.roomba.stream import encode_frame
from sim.emulators.pty import PtyDevice

BANNER = b"bl-start\r\nSTR730\r\nbootloader id: #x47186549 82ECCFFF\r\nr3_robot/tags/release-3.3.0:4876\r\n"


def _s16(v: int) -> int:
    return ((int(v) + 32768) % 65536) - 32768


class RoombaEmulator(PtyDevice):
    name = "roomba"
    tick_period_s = 0.015

    def __init__(self, link_dir=None, baudrate: int = 115200, geometry: Geometry = Geometry(),
                 mode_report_offset: int = 0):
        self.geometry = geometry
        self.mode_report_offset = mode_report_offset
        self.decoder = oi.CommandDecoder()
        self.mode = oi.Mode.OFF
        self.asleep = False
        self.stream_ids: tuple[int, ...] = ()
        self.streaming = False
        self.right_mm_s = 0
        self.left_mm_s = 0
        self.enc = [0, 0]  # left, right
        self._frac = [0.0, 0.0]
        self.hazards = {"bump_left": False, "bump_right": False, "wheel_drop_left": False,
                        "wheel_drop_right": False, "cliff_left": False, "cliff_front_left": False,
                        "cliff_front_right": False, "cliff_right": False}
        self.voltage_v = 16.1
        self.current_a = -0.9
        self.charge_mah = 2400
        self.capacity_mah = 2696
        self.charging_state = 0
        self.commands_seen: list[str] = []
        self.frames_sent = 0
        super().__init__(link_dir, baudrate=baudrate)

    # ------------------------------------------------------------ world side
    def advance(self, d_left_m: float, d_right_m: float) -> None:
        """Add wheel travel. The counters follow the commanded direction (square-wave encoders):
        a wheel moved while commanded to stand still counts up."""
        with self._lock:
            for i, (d, cmd) in enumerate(((d_left_m, self.left_mm_s), (d_right_m, self.right_mm_s))):
                ticks = abs(d) / self.geometry.m_per_tick
                sign = -1.0 if cmd < 0 else 1.0
                self._frac[i] += sign * ticks
                whole = math.trunc(self._frac[i])
                self._frac[i] -= whole
                self.enc[i] = _s16(self.enc[i] + whole)

    def set_hazards(self, **flags: bool) -> None:
        with self._lock:
            for k, v in flags.items():
                if k not in self.hazards:
                    raise KeyError(k)
                self.hazards[k] = bool(v)
            safety = any(self.hazards[k] for k in self.hazards if not k.startswith("bump"))
            if safety and self.mode == oi.Mode.SAFE:
                self.mode = oi.Mode.PASSIVE
                self.right_mm_s = self.left_mm_s = 0

    def wheel_speeds(self) -> tuple[float, float]:
        """(left, right) m/s the robot is driving now."""
        with self._lock:
            if self.mode not in (oi.Mode.SAFE, oi.Mode.FULL) or self.asleep:
                return 0.0, 0.0
            return self.left_mm_s / 1000.0, self.right_mm_s / 1000.0

    def body_command(self) -> tuple[float, float]:
        left, right = self.wheel_speeds()
        return body_speeds(left, right, self.geometry.wheel_base_m)

    # ------------------------------------------------------------ OI side
    def values(self) -> dict:
        v = dict(self.hazards)
        v.update(oi_mode=int(self.mode) + self.mode_report_offset, voltage_v=self.voltage_v,
                 current_a=self.current_a, charge_mah=self.charge_mah, capacity_mah=self.capacity_mah,
                 charging_state=self.charging_state, temperature_c=24,
                 left_encoder_counts=self.enc[0], right_encoder_counts=self.enc[1],
                 requested_right_velocity_m_s=self.right_mm_s / 1000.0,
                 requested_left_velocity_m_s=self.left_mm_s / 1000.0,
                 stream_packet_count=len(self.stream_ids))
        return v

    def on_bytes(self, data: bytes) -> None:
        if self.asleep:
            return
        for cmd in self.decoder.feed(data):
            self.commands_seen.append(cmd.name)
            self._handle(cmd)

    def _handle(self, cmd: oi.OICommand) -> None:
        op = cmd.op
        if op == oi.Op.RESET:
            self.mode, self.streaming = oi.Mode.OFF, False
            self.right_mm_s = self.left_mm_s = 0
            self.write(BANNER)
            return
        if op == oi.Op.START:
            self.mode = oi.Mode.PASSIVE
            self.right_mm_s = self.left_mm_s = 0
            return
        if self.mode == oi.Mode.OFF:
            return  # Off listens only for Start
        if op in (oi.Op.SAFE, oi.Op.CONTROL):
            if not any(v for k, v in self.hazards.items() if not k.startswith("bump")):
                self.mode = oi.Mode.SAFE
        elif op == oi.Op.FULL:
            self.mode = oi.Mode.FULL
        elif op == oi.Op.POWER:
            self.mode, self.streaming, self.asleep = oi.Mode.PASSIVE, False, True
        elif op == oi.Op.STOP:
            self.mode, self.streaming = oi.Mode.OFF, False
            self.right_mm_s = self.left_mm_s = 0
        elif op == oi.Op.DRIVE_DIRECT and self.mode in (oi.Mode.SAFE, oi.Mode.FULL):
            self.right_mm_s = max(-500, min(500, cmd.s16(0)))
            self.left_mm_s = max(-500, min(500, cmd.s16(1)))
        elif op == oi.Op.DRIVE and self.mode in (oi.Mode.SAFE, oi.Mode.FULL):
            self._drive(cmd.s16(0), int.from_bytes(cmd.data[2:4], "big", signed=True))
        elif op == oi.Op.STREAM:
            self.stream_ids, self.streaming = cmd.ids, bool(cmd.ids)
        elif op == oi.Op.PAUSE_RESUME_STREAM:
            self.streaming = bool(cmd.data[0]) and bool(self.stream_ids)
        elif op == oi.Op.QUERY_LIST:
            self._reply(cmd.ids)
        elif op == oi.Op.SENSORS:
            self._reply(cmd.data[:1])
        elif op == oi.Op.BAUD:
            self.baudrate = oi.BAUD_CODES.get(cmd.data[0], self.baudrate)

    def _reply(self, ids) -> None:
        try:
            self.write(encode_reply(ids, self.values()))
        except Exception:  # unknown id: the robot sends nothing useful
            pass

    def _drive(self, velocity: int, radius: int) -> None:
        half = self.geometry.wheel_base_m * 500.0  # mm
        if radius in (-32768, 32767):  # straight (0x8000 reads as -32768 signed)
            r = l = velocity
        elif radius == -1:
            r, l = -velocity, velocity
        elif radius == 1:
            r, l = velocity, -velocity
        else:
            r = velocity * (radius + half) / radius
            l = velocity * (radius - half) / radius
        self.right_mm_s = int(max(-500, min(500, r)))
        self.left_mm_s = int(max(-500, min(500, l)))

    def tick(self, now: float) -> None:
        if self.streaming and self.mode != oi.Mode.OFF and not self.asleep:
            self.write(encode_frame(self.stream_ids, self.values()))
            self.frames_sent += 1

    def on_unplug(self) -> None:
        self.decoder = oi.CommandDecoder()
        self.streaming = False
