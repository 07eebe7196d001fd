"""Sensor packet table (ids, sizes, signedness, units) and decoders/encoders.

Decoded values are in SI: distance and velocities in m and m/s, angle in rad, voltage in V,
currents in A, battery charge/capacity in mAh, temperature in deg C. Bit fields become named
booleans. Encoder counts stay raw (odometry unwraps them). The encoders are the device side,
for emulators and tests: they turn the same SI values back into the robot's bytes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from swarmd.errors import ConfigError, RemoteProtocolError


class PacketLengthError(RemoteProtocolError):
    """A reply or frame carried the wrong number of data bytes for a packet."""


@dataclass(frozen=True)
class Field:
    """One sensor packet. `bits` names bit 0, 1, ... of a bit-field packet (None = unused bit)."""

    pid: int
    name: str
    size: int
    signed: bool = False
    scale: float = 1.0  # SI value = raw * scale
    bits: tuple[str | None, ...] = ()

    def decode(self, data: bytes) -> dict[str, Any]:
        raw = int.from_bytes(data, "big", signed=self.signed)
        if self.bits:
            return {name: bool(raw >> i & 1) for i, name in enumerate(self.bits) if name}
        if self.scale == 1.0:
            return {self.name: raw}
        return {self.name: raw * self.scale}

    def encode(self, values: Mapping[str, Any]) -> bytes:
        if self.bits:
            raw = sum(1 << i for i, name in enumerate(self.bits) if name and values.get(name))
        else:
            value = values.get(self.name, 0)
            raw = int(round(value / self.scale)) if self.scale != 1.0 else int(value)
            low, high = ((-(1 << (8 * self.size - 1)), (1 << (8 * self.size - 1)) - 1)
                         if self.signed else (0, (1 << (8 * self.size)) - 1))
            if not low <= raw <= high:
                raise ConfigError(self.name, value, f"raw value {raw} outside {low}..{high}")
        return raw.to_bytes(self.size, "big", signed=self.signed)


MM = 1e-3
DEG = math.pi / 180.0

_SINGLE = [
    Field(7, "bumps_wheel_drops", 1, bits=("bump_right", "bump_left", "wheel_drop_right", "wheel_drop_left")),
    Field(8, "wall", 1),
    Field(9, "cliff_left", 1),
    Field(10, "cliff_front_left", 1),
    Field(11, "cliff_front_right", 1),
    Field(12, "cliff_right", 1),
    Field(13, "virtual_wall", 1),
    Field(14, "overcurrents", 1, bits=("overcurrent_side_brush", None, "overcurrent_main_brush",
                                        "overcurrent_right_wheel", "overcurrent_left_wheel")),
    Field(15, "dirt_detect", 1),
    Field(16, "unused_16", 1),
    Field(17, "ir_omni", 1),
    Field(18, "buttons", 1),
    Field(19, "distance_m", 2, True, MM),
    Field(20, "angle_rad", 2, True, DEG),
    Field(21, "charging_state", 1),
    Field(22, "voltage_v", 2, False, 1e-3),
    Field(23, "current_a", 2, True, 1e-3),
    Field(24, "temperature_c", 1, True),
    Field(25, "charge_mah", 2),
    Field(26, "capacity_mah", 2),
    Field(27, "wall_signal", 2),
    Field(28, "cliff_left_signal", 2),
    Field(29, "cliff_front_left_signal", 2),
    Field(30, "cliff_front_right_signal", 2),
    Field(31, "cliff_right_signal", 2),
    Field(32, "unused_32", 1),
    Field(33, "unused_33", 2),
    Field(34, "charging_sources", 1, bits=("charger_internal", "charger_home_base")),
    Field(35, "oi_mode", 1),
    Field(36, "song_number", 1),
    Field(37, "song_playing", 1),
    Field(38, "stream_packet_count", 1),
    Field(39, "requested_velocity_m_s", 2, True, MM),
    Field(40, "requested_radius_m", 2, True, MM),
    Field(41, "requested_right_velocity_m_s", 2, True, MM),
    Field(42, "requested_left_velocity_m_s", 2, True, MM),
    Field(43, "left_encoder_counts", 2, True),
    Field(44, "right_encoder_counts", 2, True),
    Field(45, "light_bumper", 1, bits=("light_bumper_left", "light_bumper_front_left",
                                        "light_bumper_center_left", "light_bumper_center_right",
                                        "light_bumper_front_right", "light_bumper_right")),
    Field(46, "light_bump_left_signal", 2),
    Field(47, "light_bump_front_left_signal", 2),
    Field(48, "light_bump_center_left_signal", 2),
    Field(49, "light_bump_center_right_signal", 2),
    Field(50, "light_bump_front_right_signal", 2),
    Field(51, "light_bump_right_signal", 2),
    Field(52, "ir_left", 1),
    Field(53, "ir_right", 1),
    Field(54, "left_motor_current_a", 2, True, 1e-3),
    Field(55, "right_motor_current_a", 2, True, 1e-3),
    Field(56, "main_brush_current_a", 2, True, 1e-3),
    Field(57, "side_brush_current_a", 2, True, 1e-3),
    Field(58, "stasis", 1, bits=("stasis_toggling", "stasis_disabled")),
]

FIELDS: dict[int, Field] = {f.pid: f for f in _SINGLE}

#: Group packets: members' data concatenated in id order.
GROUPS: dict[int, tuple[int, ...]] = {
    0: tuple(range(7, 27)),
    1: tuple(range(7, 17)),
    2: tuple(range(17, 21)),
    3: tuple(range(21, 27)),
    4: tuple(range(27, 35)),
    5: tuple(range(35, 43)),
    6: tuple(range(7, 43)),
    100: tuple(range(7, 59)),
    101: tuple(range(43, 59)),
    106: tuple(range(46, 52)),
    107: tuple(range(54, 59)),
}

#: Data size in bytes of every supported packet id (single or group).
PACKETS: dict[int, int] = {pid: f.size for pid, f in FIELDS.items()}
PACKETS.update({gid: sum(FIELDS[m].size for m in members) for gid, members in GROUPS.items()})


def packet_size(pid: int) -> int:
    try:
        return PACKETS[pid]
    except KeyError:
        raise ConfigError("packet_id", pid, "unknown or unsupported packet id") from None


def members(pid: int) -> tuple[int, ...]:
    """The single packets a packet id stands for (itself, or a group's members)."""
    return GROUPS.get(pid, (pid,))


def decode_packet(pid: int, data: bytes) -> dict[str, Any]:
    """Decode one packet's data bytes (single or group) into named SI values."""
    size = packet_size(pid)
    if len(data) != size:
        raise PacketLengthError(f"packet {pid}: {len(data)} data bytes, expected {size}")
    out: dict[str, Any] = {}
    offset = 0
    for m in members(pid):
        f = FIELDS[m]
        out.update(f.decode(data[offset: offset + f.size]))
        offset += f.size
    return out


def encode_packet(pid: int, values: Mapping[str, Any]) -> bytes:
    """Device side: the data bytes of a packet from named SI values (missing ones are 0)."""
    packet_size(pid)
    return b"".join(FIELDS[m].encode(values) for m in members(pid))


def reply_length(ids) -> int:
    """Bytes in a Sensors / Query List reply for these ids."""
    return sum(packet_size(pid) for pid in ids)


def decode_reply(ids, data: bytes) -> dict[str, Any]:
    """Decode a Query List (or Sensors) reply: data bytes of each id in order, nothing else."""
    ids = list(ids)
    expected = reply_length(ids)
    if len(data) != expected:
        raise PacketLengthError(f"query reply for {ids}: {len(data)} bytes, expected {expected}")
    out: dict[str, Any] = {}
    offset = 0
    for pid in ids:
        size = PACKETS[pid]
        out.update(decode_packet(pid, data[offset: offset + size]))
        offset += size
    return out


def encode_reply(ids, values: Mapping[str, Any]) -> bytes:
    """Device side: the reply to a Query List for these ids."""
    return b"".join(encode_packet(pid, values) for pid in ids)
