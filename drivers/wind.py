"""Wind sources for the hardware driver: fixed, broadcast on Zenoh (as in the paper's experiments,
where the wind was "manually provided (broadcasted) to the robots"), or a serial anemometer.

All report the air velocity in the world frame, pointing where the air moves to (swarmd.driver).
The serial anemometer speaks NMEA 0183 MWV (`$WIMWV,<angle>,<R|T>,<speed>,<M|N|K>,A*hh`), the
output of most ultrasonic anemometers: the angle is where the wind comes FROM, in degrees
clockwise from the bow. R (relative) readings are apparent wind; the robot's own velocity is added
back to get the air velocity over the ground. Bad sentences and messages are counted and dropped.
The anemometer is a SerialDevice (drivers/device.py): missing at boot, unplugged and replugged
like the other serial devices.
"""

from __future__ import annotations

import math
import time

import numpy as np

from drivers.device import SerialDevice
from swarmd import keys, messages
from swarmd.errors import ConfigError

_SPEED_UNITS = {"M": 1.0, "N": 0.514444, "K": 1.0 / 3.6}


class FixedWind:
    def __init__(self, speed_mps: float, direction_rad: float):
        self.vector = np.array([speed_mps * math.cos(direction_rad), speed_mps * math.sin(direction_rad)])

    def open(self) -> None:
        pass

    def latest(self, pose=None, velocity=None) -> np.ndarray:
        return self.vector.copy()

    def faults(self, now=None) -> tuple[str, ...]:
        return ()

    def status(self, now=None) -> str:
        return "ok"

    def close(self) -> None:
        pass


class ZenohWind:
    """Subscribes to swarm/<swarm>/wind: msgpack {"v":1,"t":float,"wind":[u,v]}."""

    def __init__(self, session, swarm_id: str, stale_after_s: float = 3.0):
        if session is None:
            raise ConfigError("driver.wind.source", "zenoh", "needs a Zenoh session (none was given)")
        self.session = session
        self.key = keys.wind(swarm_id)
        self.stale_after_s = stale_after_s
        self.drops = messages.DropCounter()
        self._wind: np.ndarray | None = None
        self._t: float | None = None
        self._sub = None

    def open(self) -> None:
        self._sub = self.session.declare_subscriber(self.key, self._on_sample)

    def _on_sample(self, sample) -> None:
        msg = messages.receive_sample("wind", sample, self.drops)
        if msg is None:
            return
        self._wind = np.asarray(msg["wind"], dtype=float)
        self._t = time.monotonic()

    def latest(self, pose=None, velocity=None) -> np.ndarray | None:
        w = self._wind
        return None if w is None else w.copy()

    def faults(self, now=None) -> tuple[str, ...]:
        now = time.monotonic() if now is None else now
        if self._t is None or now - self._t > self.stale_after_s:
            return ("stale:wind",)
        return ()

    def status(self, now=None) -> str:
        return "stale" if self.faults(now) else "ok"

    def close(self) -> None:
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:
                pass
            self._sub = None


def parse_mwv(line: bytes) -> tuple[float, str, float]:
    """One NMEA MWV sentence -> (angle_deg from the bow clockwise, 'R' or 'T', speed m/s).
    Raises ValueError naming what is wrong."""
    text = line.strip().decode("ascii", errors="replace")
    if not text.startswith("$") or "*" not in text:
        raise ValueError(f"not an NMEA sentence: {text[:30]!r}")
    body, _, cs = text[1:].rpartition("*")
    x = 0
    for ch in body.encode("ascii", errors="replace"):
        x ^= ch
    if len(cs) != 2 or cs.upper() != f"{x:02X}":
        raise ValueError(f"checksum {cs!r} != {x:02X}")
    f = body.split(",")
    if len(f) < 6 or not f[0].endswith("MWV"):
        raise ValueError(f"not an MWV sentence: {f[0]!r}")
    if f[5][:1] != "A":
        raise ValueError("reading flagged invalid (status V)")
    if f[2] not in ("R", "T") or f[4] not in _SPEED_UNITS:
        raise ValueError(f"reference {f[2]!r} or unit {f[4]!r} not understood")
    angle, speed = float(f[1]), float(f[3]) * _SPEED_UNITS[f[4]]
    if not (0.0 <= angle <= 360.0 and 0.0 <= speed < 100.0):
        raise ValueError(f"angle {angle} or speed {speed} out of range")
    return angle, f[2], speed


def mwv_to_world(angle_deg: float, reference: str, speed: float, pose, velocity) -> np.ndarray:
    """Air velocity in the world frame from an MWV reading taken on a robot at `pose` moving at
    `velocity` = [v, omega]."""
    th = float(pose[2])
    to_dir = th - math.radians(angle_deg) + math.pi  # from-bearing (CW from bow) -> to-direction (CCW)
    w = np.array([speed * math.cos(to_dir), speed * math.sin(to_dir)])
    if reference == "R":  # apparent wind = air velocity - robot velocity
        v = float(velocity[0])
        w = w + np.array([v * math.cos(th), v * math.sin(th)])
    return w


class SerialAnemometer(SerialDevice):
    """An NMEA MWV talker on a serial port (no handshake: it just talks). `latest(pose, velocity)`
    is the wind-source interface: the newest reading turned into the world frame."""

    def __init__(self, port: str, baudrate: int = 4800, stale_after_s: float = 2.0):
        super().__init__(port, "wind", baudrate, stale_after_s)
        self.bad_sentences = 0
        self.last_bad_sentence = ""
        self._buf = bytearray()

    def setup(self) -> None:
        pass

    def on_link(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes, now: float | None = None) -> None:
        self._buf += data
        if len(self._buf) > 4096:
            self._buf = self._buf[-200:]
        while b"\n" in self._buf:
            line, _, rest = bytes(self._buf).partition(b"\n")
            self._buf = bytearray(rest)
            if not line.strip():
                continue
            try:
                self.publish(parse_mwv(line), time.monotonic() if now is None else now)
            except ValueError as exc:
                self.bad_sentences += 1
                self.last_bad_sentence = str(exc)

    on_data = feed

    def latest(self, pose=(0.0, 0.0, 0.0), velocity=(0.0, 0.0)) -> np.ndarray | None:
        r = super().latest()
        return None if r is None else mwv_to_world(*r, pose, velocity)
