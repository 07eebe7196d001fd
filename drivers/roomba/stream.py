"""Stream frames (opcode 148 replies), Query List replies and the Reset banner.

A frame is `19, N, id1, data1..., idk, datak..., checksum`, where N counts the id and data bytes and
the checksum makes every byte from the 19 through the checksum sum to 0 mod 256. `StreamParser` is a
byte-level state machine: feed it whatever read() returned (a partial frame, several frames,
garbage) and it returns the whole, valid frames found so far. On any mismatch (length, checksum,
ids) it drops only the 19 it had taken as a header and hunts again from the next byte, since
data bytes can also be 19. It counts corrupt frames and skipped bytes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from drivers.roomba.packets import PACKETS, decode_packet, decode_reply, encode_packet, reply_length
from swarmd.errors import ConfigError

HEADER = 19


@dataclass(frozen=True)
class StreamFrame:
    """One valid stream frame: the decoded values of every packet in it."""

    values: dict[str, Any] = field(hash=False)
    ids: tuple[int, ...] = ()


def checksum(body: bytes) -> int:
    """The byte that makes sum(body + checksum) == 0 mod 256."""
    return (-sum(body)) & 0xFF


def encode_frame(ids, values) -> bytes:
    """Device side: one stream frame for these packet ids."""
    body = bytearray()
    for pid in ids:
        body.append(pid)
        body += encode_packet(pid, values)
    frame = bytes([HEADER, len(body)]) + body
    return frame + bytes([checksum(frame)])


class StreamParser:
    """Resynchronising parser for the frames of one Stream request (the ids it asked for)."""

    def __init__(self, ids) -> None:
        ids = tuple(ids)
        if not ids:
            raise ConfigError("stream_ids", ids, "must not be empty")
        for pid in ids:
            if pid not in PACKETS:
                raise ConfigError("stream_ids", pid, "unknown or unsupported packet id")
        self.ids = ids
        self.body_length = sum(1 + PACKETS[pid] for pid in ids)  # the N byte
        if self.body_length > 255:
            raise ConfigError("stream_ids", ids, f"frame body of {self.body_length} bytes exceeds 255")
        self._buf = bytearray()
        self.frames = 0
        self.corrupt_frames = 0
        self.skipped_bytes = 0

    def feed(self, data: bytes) -> list[StreamFrame]:
        self._buf += data
        out: list[StreamFrame] = []
        buf = self._buf
        total = self.body_length + 3
        while True:
            start = buf.find(HEADER)
            if start < 0:
                self.skipped_bytes += len(buf)
                buf.clear()
                break
            if start:
                self.skipped_bytes += start
                del buf[:start]
            if len(buf) < 2:
                break
            if buf[1] != self.body_length:
                self._drop_header()
                continue
            if len(buf) < total:
                break
            frame = bytes(buf[:total])
            values = self._decode(frame) if sum(frame) & 0xFF == 0 else None
            if values is None:
                self._drop_header()
                continue
            del buf[:total]
            self.frames += 1
            out.append(StreamFrame(values, self.ids))
        return out

    def _drop_header(self) -> None:
        self.corrupt_frames += 1
        self.skipped_bytes += 1
        del self._buf[0]

    def _decode(self, frame: bytes) -> dict[str, Any] | None:
        values: dict[str, Any] = {}
        offset = 2
        for pid in self.ids:
            if frame[offset] != pid:
                return None
            size = PACKETS[pid]
            values.update(decode_packet(pid, frame[offset + 1: offset + 1 + size]))
            offset += 1 + size
        return values


class ReplyReader:
    """Collects the reply to one Sensors/Query List request: exactly reply_length(ids) bytes."""

    def __init__(self, ids) -> None:
        self.ids = tuple(ids)
        self.length = reply_length(self.ids)
        self._buf = bytearray()

    def feed(self, data: bytes) -> tuple[dict[str, Any] | None, bytes]:
        """Returns (decoded values or None while incomplete, bytes left over after the reply)."""
        self._buf += data
        if len(self._buf) < self.length:
            return None, b""
        reply, rest = bytes(self._buf[: self.length]), bytes(self._buf[self.length:])
        self._buf.clear()
        return decode_reply(self.ids, reply), rest


_TEXT = set(range(0x20, 0x7F)) | {0x09, 0x0A, 0x0D}


def split_banner(data: bytes) -> tuple[list[str], bytes]:
    """Strip the text banner the robot prints after Reset (opcode 7).

    Removes leading complete lines of printable ASCII (ending in LF), returns them as strings
    (the firmware version is in there) and the bytes after them.
    """
    lines: list[str] = []
    pos = 0
    while True:
        end = data.find(b"\n", pos)
        if end < 0:
            break
        line = data[pos: end + 1]
        if not all(b in _TEXT for b in line):
            break
        text = line.decode("ascii").strip()
        if text:
            lines.append(text)
        pos = end + 1
    return lines, data[pos:]
