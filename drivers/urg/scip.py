"""SCIP 2.0 codec (sans-I/O): command encoders, a line-based reply parser, and the device side.

Host side: the encoders return the bytes of a command line; `ScipParser.feed(bytes)` returns
typed reply events once a reply (ending in an empty line) is complete; `ScipConnection` adds echo
matching, so a late reply to an older command or tag is reported as `StaleReply` and never taken
as the answer to the current one. Device side (emulators, tests): `parse_command` and the
`encode_*_reply` functions build the sensor's bytes from ranges.

Rules (Hokuyo SCIP 2.0 spec, see docs/hardware.md): each line carries a checksum character
(sum of the payload bytes, low 6 bits, plus 0x30); `NAME:value;s` info lines leave the semicolon
out of the sum; data lines hold at most 64 characters plus the sum and the characters of all data
lines are joined before being cut into 2- or 3-character values (6 bits per character, most
significant first); values below DMIN (20 mm) are error codes, not distances.

Bad command arguments raise ConfigError (local fault). What the sensor sends wrong (checksum,
over-long line, bad length) becomes a `CorruptReply` event, and the parser carries on after the
end of that reply. Status codes the sensor reports become `ScipStatusError` via `check_status`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from swarmd.errors import ConfigError, RemoteProtocolError

LF = b"\n"
DATA_CHARS_PER_LINE = 64
DEFAULT_MAX_LINE = 100  # bytes before LF; data lines are 65 (64 + sum), margin for info lines
DMIN_MM = 20

_TAG = re.compile(r"^[A-Za-z0-9 ._+@]{0,16}$")


# ----------------------------------------------------------------- encodings

def checksum(payload: bytes) -> int:
    """SCIP line checksum: low 6 bits of the byte sum, plus 0x30."""
    return (sum(payload) & 0x3F) + 0x30


def decode_value(chars: bytes | str) -> int:
    """One 2-, 3- or 4-character value (`CB` = 1234, `1Dh` = 5432, `m2@0` = 16000000)."""
    if isinstance(chars, str):
        chars = chars.encode("ascii")
    value = 0
    for c in chars:
        if not 0x30 <= c <= 0x6F:
            raise ScipDecodeError(f"character {chr(c)!r} outside the SCIP 6-bit range")
        value = (value << 6) | (c - 0x30)
    return value


def encode_value(value: int, chars: int) -> bytes:
    if not 0 <= value < 1 << (6 * chars):
        raise ConfigError("value", value, f"does not fit in {chars} SCIP characters")
    return bytes(0x30 + ((value >> (6 * (chars - 1 - i))) & 0x3F) for i in range(chars))


def decode_values(data: bytes, chars: int) -> np.ndarray:
    """Vectorised decoding of joined data characters into an int array."""
    if len(data) % chars:
        raise ScipDecodeError(f"{len(data)} data characters is not a multiple of {chars}")
    arr = np.frombuffer(data, dtype=np.uint8).astype(np.int64) - 0x30
    if arr.size and (arr.min() < 0 or arr.max() > 0x3F):
        raise ScipDecodeError("data character outside the SCIP 6-bit range")
    arr = arr.reshape(-1, chars)
    out = np.zeros(arr.shape[0], dtype=np.int64)
    for i in range(chars):
        out = (out << 6) | arr[:, i]
    return out


def encode_values(values, chars: int) -> bytes:
    """Vectorised inverse of decode_values."""
    v = np.asarray(values, dtype=np.int64)
    if v.size and (v.min() < 0 or v.max() >= 1 << (6 * chars)):
        raise ConfigError("values", int(v.max() if v.max() >= 0 else v.min()),
                          f"outside 0..{(1 << (6 * chars)) - 1} for {chars}-character encoding")
    cols = [((v >> (6 * (chars - 1 - i))) & 0x3F) + 0x30 for i in range(chars)]
    return np.stack(cols, axis=1).astype(np.uint8).tobytes()


def ranges_m(raw: np.ndarray, dmin_mm: int = DMIN_MM) -> np.ndarray:
    """Raw mm values to metres; values below DMIN are error codes -> np.inf ("no return")."""
    raw = np.asarray(raw)
    return np.where(raw < dmin_mm, np.inf, raw / 1000.0)


def step_angles(start: int, end: int, cluster: int = 1, ares: int = 1024, afrt: int = 384) -> np.ndarray:
    """Robot-frame angle (rad, CCW, 0 ahead) of each value of a scan from start to end.

    A cluster of c steps gets the angle of its middle step.
    """
    c = max(cluster, 1)
    n = math.ceil((end - start + 1) / c)
    first = start + np.arange(n) * c
    last = np.minimum(first + c - 1, end)
    return ((first + last) / 2.0 - afrt) * (2.0 * math.pi / ares)


# ----------------------------------------------------------------- errors

class ScipDecodeError(RemoteProtocolError):
    """The sensor sent characters that cannot be decoded."""


class ScipStatusError(RemoteProtocolError):
    """The sensor answered a command with an error status."""

    def __init__(self, command: str, status: str, name: str):
        self.command = command
        self.status = status
        self.name = name
        super().__init__(f"{command}: status {status!r} ({name})")


_INVALID_COMMAND = {
    "0A": "cannot_build_reply", "0B": "buffer_shortage_or_repeated", "0C": "too_few_parameters",
    "0D": "undefined_command", "0E": "undefined_command_2", "0F": "too_few_parameters_2",
    "0G": "string_too_long", "0H": "bad_string_character", "0I": "firmware_update_mode",
}
_SCAN_PARAMS = {"01": "bad_start_step", "02": "bad_end_step", "03": "bad_cluster_count",
                "04": "end_step_out_of_range", "05": "end_step_before_start"}


def status_name(command: str, status: str) -> str:
    """A short name for a status code of a command ("ok" when it is a success)."""
    if status in ("00",) or (command == "SCIP2.0" and status in ("0", "0E")):
        return "ok"
    if command == "BM" and status == "02":
        return "ok"  # laser already on
    if command in ("MD", "MS") and status == "99":
        return "ok"  # a scan of a running stream
    if status in _INVALID_COMMAND:
        return _INVALID_COMMAND[status]
    if command in ("GD", "GS", "MD", "MS"):
        if status in _SCAN_PARAMS:
            return _SCAN_PARAMS[status]
        if command in ("GD", "GS") and status == "10":
            return "laser_off"
        if command in ("MD", "MS"):
            if status == "06":
                return "bad_scan_interval"
            if status == "07":
                return "bad_scan_count"
            if status == "98":
                return "resumed_after_laser_check"
        if status.isdigit() and 21 <= int(status) <= 49:
            return "stopped_for_error_check"
        if status.isdigit() and 50 <= int(status) <= 98:
            return "hardware_fault"
    if command == "BM" and status == "01":
        return "laser_fault"
    if command == "TM":
        return {"01": "bad_control_code", "02": "already_in_adjust_mode",
                "03": "already_out_of_adjust_mode", "04": "not_in_adjust_mode"}.get(status, "error")
    return "error"


def check_status(reply) -> None:
    """Raise ScipStatusError unless the reply's status is a success for its command."""
    name = status_name(reply.echo.code, reply.status)
    if name != "ok":
        raise ScipStatusError(reply.echo.code, reply.status, name)


# ----------------------------------------------------------------- commands (host side)

def _tag(tag: str | None) -> bytes:
    if tag is None or tag == "":
        return b""
    if not isinstance(tag, str) or not _TAG.match(tag):
        raise ConfigError("tag", tag, "must be up to 16 of letters, digits, space . _ + @")
    return b";" + tag.encode("ascii")


def _digits(name: str, value: int, width: int, low: int, high: int) -> bytes:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise ConfigError(name, value, f"must be an integer in {low}..{high}")
    return f"{value:0{width}d}".encode("ascii")


def scip2(tag: str | None = None) -> bytes:
    return b"SCIP2.0" + _tag(tag) + LF


def _simple(code: bytes):
    def encode(tag: str | None = None) -> bytes:
        return code + _tag(tag) + LF
    encode.__name__ = code.decode().lower()
    encode.__doc__ = f"The {code.decode()} command line."
    return encode


vv = _simple(b"VV")
pp = _simple(b"PP")
ii = _simple(b"II")
bm = _simple(b"BM")
qt = _simple(b"QT")
rs = _simple(b"RS")


def _scan_params(start: int, end: int, cluster: int) -> bytes:
    s = _digits("start_step", start, 4, 0, 9999)
    e = _digits("end_step", end, 4, 0, 9999)
    if end < start:
        raise ConfigError("end_step", end, f"must not be below start_step {start}")
    return s + e + _digits("cluster", cluster, 2, 0, 99)


def gd(start: int, end: int, cluster: int = 1, tag: str | None = None) -> bytes:
    """GD: the latest scan once, 3-character values (needs BM first)."""
    return b"GD" + _scan_params(start, end, cluster) + _tag(tag) + LF


def gs(start: int, end: int, cluster: int = 1, tag: str | None = None) -> bytes:
    """GS: like GD with 2-character values (4095 mm cap)."""
    return b"GS" + _scan_params(start, end, cluster) + _tag(tag) + LF


def md(start: int, end: int, cluster: int = 1, interval: int = 0, scans: int = 0,
       tag: str | None = None) -> bytes:
    """MD: stream scans, 3-character values. scans=0 streams until QT; interval skips frames."""
    return (b"MD" + _scan_params(start, end, cluster) + _digits("scan_interval", interval, 1, 0, 9)
            + _digits("scan_count", scans, 2, 0, 99) + _tag(tag) + LF)


def ms(start: int, end: int, cluster: int = 1, interval: int = 0, scans: int = 0,
       tag: str | None = None) -> bytes:
    return b"MS" + md(start, end, cluster, interval, scans, tag)[2:]


# ----------------------------------------------------------------- events

@dataclass(frozen=True)
class Echo:
    """The echo line of a reply: the command line the sensor is answering."""

    raw: str
    code: str  # "GD", "MD", ..., or "SCIP2.0"
    params: str
    tag: str

    @classmethod
    def parse(cls, line: bytes) -> "Echo":
        text = line.decode("ascii", errors="replace")
        body, _, tag = text.partition(";")
        code = "SCIP2.0" if body.startswith("SCIP2.0") else body[:2]
        return cls(text, code, body[len(code):], tag)

    @property
    def chars(self) -> int:
        return 2 if self.code in ("GS", "MS") else 3

    def scan_geometry(self) -> tuple[int, int, int]:
        p = self.params
        if len(p) < 10 or not p[:10].isdigit():
            raise ScipDecodeError(f"echo {self.raw!r} has no start/end/cluster")
        return int(p[0:4]), int(p[4:8]), int(p[8:10])

    @property
    def remaining(self) -> int | None:
        """MD/MS: the remaining-scans field of a stream reply's echo."""
        if self.code in ("MD", "MS") and len(self.params) >= 13 and self.params[11:13].isdigit():
            return int(self.params[11:13])
        return None

    def stream_key(self) -> tuple[str, str, str]:
        """What stays the same across the replies of one MD/MS stream (remaining count aside)."""
        return (self.code, self.params[:11], self.tag)


@dataclass(frozen=True)
class StatusReply:
    echo: Echo
    status: str

    @property
    def ok(self) -> bool:
        return status_name(self.echo.code, self.status) == "ok"


@dataclass(frozen=True)
class InfoReply(StatusReply):
    """VV / PP / II: NAME -> value lines."""

    info: dict = field(default_factory=dict, hash=False)


@dataclass(frozen=True, eq=False)
class ScanReply(StatusReply):
    """GD/GS, or one scan of an MD/MS stream (status 99)."""

    timestamp_ms: int = 0
    raw: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def remaining(self) -> int | None:
        return self.echo.remaining

    def ranges_m(self, dmin_mm: int = DMIN_MM) -> np.ndarray:
        return ranges_m(self.raw, dmin_mm)


@dataclass(frozen=True)
class CorruptReply:
    """A reply that broke the protocol (checksum, length, over-long line). Dropped by the driver."""

    reason: str
    lines: tuple[bytes, ...] = ()


@dataclass(frozen=True)
class StaleReply:
    """A well-formed reply whose echo does not match the command being waited for."""

    reply: object


# ----------------------------------------------------------------- parser

def _line_ok(line: bytes) -> bool:
    return len(line) >= 2 and line[-1] == checksum(line[:-1])


def _info_line_ok(line: bytes) -> bool:
    """NAME:value;s. The semicolon is left out of the sum; for the serial-number line some
    URG-04LX firmware sums it in too, so that is accepted there (lenient rule)."""
    if len(line) < 3 or line[-2:-1] != b";":
        return False
    payload, s = line[:-2], line[-1]
    if s == checksum(payload):
        return True
    return payload.startswith(b"SERI:") and s == checksum(line[:-1])


class ScipParser:
    """Splits the byte stream into lines and replies (a reply ends with an empty line)."""

    def __init__(self, max_line: int = DEFAULT_MAX_LINE) -> None:
        self.max_line = max_line
        self._partial = bytearray()
        self._lines: list[bytes] = []
        self._overflowed = False
        self.corrupt_replies = 0

    def feed(self, data: bytes) -> list:
        events: list = []
        self._partial += data
        while True:
            idx = self._partial.find(LF)
            if idx < 0:
                if len(self._partial) > self.max_line:
                    self._overflow(events)
                    self._partial.clear()
                break
            line = bytes(self._partial[:idx])
            del self._partial[: idx + 1]
            if line.endswith(b"\r"):
                line = line[:-1]
            if len(line) > self.max_line:
                self._overflow(events)
                continue
            if line:
                self._lines.append(line)
                continue
            lines, self._lines = self._lines, []
            if self._overflowed:
                self._overflowed = False
                continue  # the rest of an over-long reply: already reported
            if lines:
                events.append(self._parse(lines))
        return events

    def _overflow(self, events: list) -> None:
        if not self._overflowed:
            self.corrupt_replies += 1
            events.append(CorruptReply(f"line longer than {self.max_line} bytes", tuple(self._lines)))
        self._overflowed = True
        self._lines = []

    def _corrupt(self, reason: str, lines) -> CorruptReply:
        self.corrupt_replies += 1
        return CorruptReply(reason, tuple(lines))

    def _parse(self, lines: list[bytes]):
        echo = Echo.parse(lines[0])
        if len(lines) < 2:
            return self._corrupt("reply without a status line", lines)
        st = lines[1]
        if len(st) == 1 and echo.code == "SCIP2.0":
            status = st.decode("ascii", errors="replace")  # SCIP 1.1 answer: no checksum
        elif len(st) == 3 and _line_ok(st):
            status = st[:2].decode("ascii")
        else:
            return self._corrupt(f"bad status line {st!r}", lines)
        body = lines[2:]
        if echo.code in ("VV", "PP", "II") and status == "00":
            info = {}
            for line in body:
                if not _info_line_ok(line):
                    return self._corrupt(f"bad info line {line!r}", lines)
                name, _, value = line[:-2].decode("ascii", errors="replace").partition(":")
                info[name] = value
            return InfoReply(echo, status, info)
        scan = echo.code in ("GD", "GS") and status == "00" or echo.code in ("MD", "MS") and status == "99"
        if not scan:
            if body:
                return self._corrupt(f"{len(body)} unexpected lines after status {status!r}", lines)
            return StatusReply(echo, status)
        return self._parse_scan(echo, status, body, lines)

    def _parse_scan(self, echo: Echo, status: str, body: list[bytes], lines):
        if not body or len(body[0]) != 5 or not _line_ok(body[0]):
            return self._corrupt("bad timestamp line", lines)
        for line in body[1:]:
            if not _line_ok(line) or len(line) > DATA_CHARS_PER_LINE + 1:
                return self._corrupt(f"bad data line {line!r}", lines)
        try:
            stamp = decode_value(body[0][:4])
            start, end, cluster = echo.scan_geometry()
            joined = b"".join(line[:-1] for line in body[1:])
            raw = decode_values(joined, echo.chars)
        except ScipDecodeError as exc:
            return self._corrupt(str(exc), lines)
        expected = math.ceil((end - start + 1) / max(cluster, 1))
        if raw.size != expected:
            return self._corrupt(f"{raw.size} values, expected {expected}", lines)
        return ScanReply(echo, status, stamp, raw)


class ScipConnection:
    """Parser plus echo matching. Call `send()` with each command line you write; replies that do
    not answer the pending command (or the running MD/MS stream) come out as StaleReply."""

    def __init__(self, max_line: int = DEFAULT_MAX_LINE) -> None:
        self.parser = ScipParser(max_line)
        self.pending: Echo | None = None
        self.stream: tuple | None = None
        self.stream_forever = False

    def send(self, line: bytes) -> bytes:
        echo = Echo.parse(line.rstrip(b"\r\n"))
        self.pending = echo
        if echo.code == "QT" or echo.code == "RS":
            pass  # the stream stops once the QT/RS reply arrives
        return line

    def receive(self, data: bytes) -> list:
        out = []
        for ev in self.parser.feed(data):
            if isinstance(ev, CorruptReply):
                out.append(ev)
                continue
            echo = ev.echo
            if self.pending is not None and echo.raw == self.pending.raw:
                self.pending = None
                if echo.code in ("MD", "MS") and ev.status == "00":
                    self.stream = echo.stream_key()
                    self.stream_forever = echo.remaining == 0
                elif echo.code in ("QT", "RS"):
                    self.stream = None
                if echo.code in ("MD", "MS") and ev.status == "99":
                    self.stream = echo.stream_key()
                out.append(ev)
            elif (self.stream is not None and echo.code in ("MD", "MS")
                  and echo.stream_key() == self.stream):
                # The last scan of a finite stream echoes remaining 0; a stream asked for with
                # 00 scans runs until QT and echoes 00 on every scan.
                if (ev.remaining == 0 and not self.stream_forever) or ev.status not in ("99", "00"):
                    self.stream = None  # last scan, or the stream ended on an error
                out.append(ev)
            else:
                out.append(StaleReply(ev))
        return out


# ----------------------------------------------------------------- device side

@dataclass(frozen=True)
class ScipCommand:
    """A command line as the sensor reads it."""

    raw: str
    code: str
    params: str
    tag: str


def parse_command(line: bytes) -> ScipCommand:
    e = Echo.parse(line.rstrip(b"\r\n"))
    return ScipCommand(e.raw, e.code, e.params, e.tag)


def encode_status_reply(echo: str, status: str) -> bytes:
    """Echo, status line and the closing empty line (SCIP 1.1 style when status is 1 char)."""
    st = status.encode("ascii")
    if len(st) == 2:
        st += bytes([checksum(st)])
    return echo.encode("ascii") + LF + st + LF + LF


def encode_info_reply(echo: str, info: dict, status: str = "00") -> bytes:
    out = bytearray(echo.encode("ascii") + LF)
    out += status.encode() + bytes([checksum(status.encode())]) + LF
    for name, value in info.items():
        payload = f"{name}:{value}".encode("ascii")
        out += payload + b";" + bytes([checksum(payload)]) + LF
    return bytes(out + LF)


def encode_data_reply(echo: str, values, timestamp_ms: int, status: str = "00", chars: int = 3) -> bytes:
    """A GD/GS (status 00) or MD/MS stream (status 99) reply carrying raw mm values."""
    out = bytearray(echo.encode("ascii") + LF)
    st = status.encode("ascii")
    out += st + bytes([checksum(st)]) + LF
    stamp = encode_value(timestamp_ms & 0xFFFFFF, 4)
    out += stamp + bytes([checksum(stamp)]) + LF
    data = encode_values(values, chars)
    for i in range(0, len(data), DATA_CHARS_PER_LINE):
        chunk = data[i: i + DATA_CHARS_PER_LINE]
        out += chunk + bytes([checksum(chunk)]) + LF
    return bytes(out + LF)


def md_echo(command: ScipCommand, remaining: int) -> str:
    """The echo of an MD/MS stream reply: the command with the scan-count field counting down."""
    p = command.params
    text = f"{command.code}{p[:11]}{remaining:02d}"
    return text + (f";{command.tag}" if command.tag else "")
