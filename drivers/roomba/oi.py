"""Open Interface opcodes and command encoders (host side), plus a command decoder (device side).

Every encoder returns the exact bytes to write. Bad arguments are the caller's fault and raise
ConfigError (a ValueError) naming the argument. 16-bit values are two's complement, high byte first.
The decoder turns a host byte stream back into typed commands, for device emulators and tests.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from swarmd.errors import ConfigError


class Op(enum.IntEnum):
    RESET = 7
    START = 128
    BAUD = 129
    CONTROL = 130
    SAFE = 131
    FULL = 132
    POWER = 133
    SPOT = 134
    CLEAN = 135
    MAX = 136
    DRIVE = 137
    MOTORS = 138
    LEDS = 139
    SONG = 140
    PLAY = 141
    SENSORS = 142
    SEEK_DOCK = 143
    DRIVE_DIRECT = 145
    DRIVE_PWM = 146
    STREAM = 148
    QUERY_LIST = 149
    PAUSE_RESUME_STREAM = 150
    STOP = 173


class Mode(enum.IntEnum):
    """OI mode as reported by packet 35."""

    OFF = 0
    PASSIVE = 1
    SAFE = 2
    FULL = 3


def mode_name(mode: int) -> str:
    """Packet 35's value as a word: 'off', 'passive', 'safe', 'full', or 'unknown (N)'."""
    return Mode(mode).name.lower() if 0 <= mode <= 3 else f"unknown ({mode})"


#: Baud opcode data byte -> bit rate.
BAUD_CODES: dict[int, int] = {
    0: 300, 1: 600, 2: 1200, 3: 2400, 4: 4800, 5: 9600, 6: 14400,
    7: 19200, 8: 28800, 9: 38400, 10: 57600, 11: 115200,
}
_RATE_TO_CODE = {rate: code for code, rate in BAUD_CODES.items()}

#: Special Drive radii.
RADIUS_STRAIGHT = 32768  # sent as 0x8000; 32767 (0x7FFF) also means straight
RADIUS_SPIN_CW = -1
RADIUS_SPIN_CCW = 1

MAX_WHEEL_MM_S = 500
MAX_RADIUS_MM = 2000


def _s16(name: str, value: int) -> bytes:
    if not isinstance(value, int) or isinstance(value, bool):
        raise ConfigError(name, value, "must be an integer")
    if not -32768 <= value <= 32767:
        raise ConfigError(name, value, "does not fit in a signed 16-bit field")
    return (value & 0xFFFF).to_bytes(2, "big")


def _ranged(name: str, value: int, low: int, high: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise ConfigError(name, value, "must be an integer")
    if not low <= value <= high:
        raise ConfigError(name, value, f"must be in {low}..{high}")
    return value


def start() -> bytes:
    return bytes([Op.START])


def safe() -> bytes:
    return bytes([Op.SAFE])


def full() -> bytes:
    return bytes([Op.FULL])


def power() -> bytes:
    return bytes([Op.POWER])


def reset() -> bytes:
    return bytes([Op.RESET])


def stop() -> bytes:
    """Opcode 173: OI goes Off and streams stop (not a wheel stop: use drive_direct(0, 0))."""
    return bytes([Op.STOP])


def baud(rate: int) -> bytes:
    """Baud opcode for a bit rate (e.g. 115200). Wait 100 ms before talking at the new rate."""
    if rate not in _RATE_TO_CODE:
        raise ConfigError("baud", rate, f"must be one of {sorted(_RATE_TO_CODE)}")
    return bytes([Op.BAUD, _RATE_TO_CODE[rate]])


def drive(velocity_mm_s: int, radius_mm: int) -> bytes:
    """Drive (137): velocity -500..500 mm/s, radius -2000..2000 mm (positive turns left) or a
    special radius: RADIUS_STRAIGHT (32768 or 32767), RADIUS_SPIN_CW (-1), RADIUS_SPIN_CCW (+1)."""
    _ranged("velocity_mm_s", velocity_mm_s, -MAX_WHEEL_MM_S, MAX_WHEEL_MM_S)
    if radius_mm in (32768, 32767):
        radius_bytes = radius_mm.to_bytes(2, "big")
    else:
        _ranged("radius_mm", radius_mm, -MAX_RADIUS_MM, MAX_RADIUS_MM)
        radius_bytes = _s16("radius_mm", radius_mm)
    return bytes([Op.DRIVE]) + _s16("velocity_mm_s", velocity_mm_s) + radius_bytes


def drive_direct(right_mm_s: int, left_mm_s: int) -> bytes:
    """Drive Direct (145): note the order, **right** wheel first, then left."""
    _ranged("right_mm_s", right_mm_s, -MAX_WHEEL_MM_S, MAX_WHEEL_MM_S)
    _ranged("left_mm_s", left_mm_s, -MAX_WHEEL_MM_S, MAX_WHEEL_MM_S)
    return bytes([Op.DRIVE_DIRECT]) + _s16("right_mm_s", right_mm_s) + _s16("left_mm_s", left_mm_s)


def _id_list(name: str, ids) -> list[int]:
    from drivers.roomba.packets import PACKETS  # local import: packets imports nothing from here

    ids = list(ids)
    if not 1 <= len(ids) <= 255:
        raise ConfigError(name, ids, "must hold 1..255 packet ids")
    for pid in ids:
        if pid not in PACKETS:
            raise ConfigError(name, pid, "unknown or unsupported packet id")
    return ids


def stream(ids) -> bytes:
    """Stream (148): a frame with these packets every 15 ms."""
    ids = _id_list("stream_ids", ids)
    return bytes([Op.STREAM, len(ids), *ids])


def pause_resume_stream(resume: bool) -> bytes:
    return bytes([Op.PAUSE_RESUME_STREAM, 1 if resume else 0])


def query_list(ids) -> bytes:
    """Query List (149): the reply is the data bytes of each id in order, no header or checksum."""
    ids = _id_list("query_ids", ids)
    return bytes([Op.QUERY_LIST, len(ids), *ids])


def sensors(packet_id: int) -> bytes:
    _id_list("packet_id", [packet_id])
    return bytes([Op.SENSORS, packet_id])


# --------------------------------------------------------------------------- device side

@dataclass(frozen=True)
class OICommand:
    """One command as the robot sees it: opcode and its data bytes."""

    op: int
    data: bytes = b""

    @property
    def name(self) -> str:
        try:
            return Op(self.op).name
        except ValueError:
            return f"OP_{self.op}"

    def s16(self, index: int) -> int:
        """The signed 16-bit value at data[2*index : 2*index+2]."""
        return int.from_bytes(self.data[2 * index: 2 * index + 2], "big", signed=True)

    @property
    def ids(self) -> tuple[int, ...]:
        """Packet ids of a Stream or Query List command."""
        return tuple(self.data[1:])


_FIXED_DATA = {
    Op.RESET: 0, Op.START: 0, Op.BAUD: 1, Op.CONTROL: 0, Op.SAFE: 0, Op.FULL: 0, Op.POWER: 0,
    Op.SPOT: 0, Op.CLEAN: 0, Op.MAX: 0, Op.DRIVE: 4, Op.MOTORS: 1, Op.LEDS: 3, Op.PLAY: 1,
    Op.SENSORS: 1, Op.SEEK_DOCK: 0, Op.DRIVE_DIRECT: 4, Op.DRIVE_PWM: 4,
    Op.PAUSE_RESUME_STREAM: 1, Op.STOP: 0,
}


class CommandDecoder:
    """Feed host bytes, get OICommand objects. Like the robot, it waits for every data byte.

    Unknown opcodes are returned as OICommand with no data (the robot ignores them).
    """

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[OICommand]:
        self._buf += data
        out: list[OICommand] = []
        while self._buf:
            op = self._buf[0]
            need = self._data_length(op)
            if need is None or len(self._buf) < 1 + need:
                break
            out.append(OICommand(op, bytes(self._buf[1: 1 + need])))
            del self._buf[: 1 + need]
        return out

    def _data_length(self, op: int) -> int | None:
        """Data bytes after the opcode, or None when more bytes are needed to know."""
        if op in _FIXED_DATA:
            return _FIXED_DATA[op]
        if op in (Op.STREAM, Op.QUERY_LIST):
            return None if len(self._buf) < 2 else 1 + self._buf[1]
        if op == Op.SONG:
            return None if len(self._buf) < 3 else 2 + 2 * self._buf[2]
        return 0
