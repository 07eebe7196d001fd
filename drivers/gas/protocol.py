"""Gas ADC bridge line protocol (sans-I/O), documented in docs/hardware.md.

The bridge (deploy/firmware/gas_bridge/gas_bridge.ino) samples each sensor's load-resistor node
and prints one ASCII line per sample set, NMEA style: a '$', comma-separated fields, '*', two hex
digits of the XOR of every byte between '$' and '*', then CR LF.

Device -> host:
    $GAS,<seq>,<ms>,<full>,<vref_mv>,<c0>,...,<cN-1>*HH   one sample set (ADC counts)
    $ID,<name>,<firmware>,<channels>,<rate_hz>*HH         reply to ID
    $OK,<command>*HH                                      a command was accepted
    $ERR,<reason>*HH                                      a command was refused
Host -> device (plain lines, LF terminated): ``ID``, ``RATE <hz>`` (1..50), ``STOP``, ``GO``.

`seq` counts sample sets modulo 65536 (gaps reveal lost lines), `ms` is the bridge's clock
(modulo 2^32), `full` is the ADC full-scale count (1023 for a 10-bit AVR, 32767 for an ADS1115
single-ended) and `vref_mv` the reference in mV: Vout = count / full * vref.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmd.errors import ConfigError, RemoteProtocolError

MAX_LINE = 160  # bytes; 8 channels of 5 digits fit in under 80
MAX_CHANNELS = 8
RATE_RANGE = (1, 50)


class GasLineError(RemoteProtocolError):
    """A line from the bridge that breaks the protocol (checksum, field count, bad number)."""


def nmea_checksum(body: bytes) -> int:
    """XOR of every byte between '$' and '*'."""
    x = 0
    for b in body:
        x ^= b
    return x


def frame(body: str) -> bytes:
    """Device side: '$' + body + '*HH' + CR LF."""
    raw = body.encode("ascii")
    return b"$" + raw + b"*%02X\r\n" % nmea_checksum(raw)


@dataclass(frozen=True)
class GasSample:
    seq: int
    device_ms: int
    full_scale: int
    vref_v: float
    counts: tuple[int, ...]

    @property
    def volts(self) -> np.ndarray:
        """Vout of each channel (V)."""
        return np.asarray(self.counts, dtype=float) / self.full_scale * self.vref_v

    @property
    def ratios(self) -> np.ndarray:
        """Vout / Vref of each channel: the ratiometric reading, independent of the supply."""
        return np.asarray(self.counts, dtype=float) / self.full_scale


@dataclass(frozen=True)
class BridgeId:
    name: str
    firmware: str
    channels: int
    rate_hz: int


@dataclass(frozen=True)
class Ack:
    command: str


@dataclass(frozen=True)
class Refused:
    reason: str


def _int(name: str, text: str, low: int, high: int) -> int:
    if not text.isdigit():
        raise GasLineError(f"{name}={text!r}: not a decimal integer")
    v = int(text)
    if not low <= v <= high:
        raise GasLineError(f"{name}={v}: outside {low}..{high}")
    return v


def parse_line(line: bytes):
    """One line (without CR LF) -> GasSample | BridgeId | Ack | Refused. Raises GasLineError."""
    if not line.startswith(b"$"):
        raise GasLineError(f"line {line[:20]!r} does not start with '$'")
    star = line.rfind(b"*")
    if star < 0 or len(line) - star != 3:
        raise GasLineError(f"line {line[:20]!r} has no '*HH' checksum")
    body = line[1:star]
    try:
        want = int(line[star + 1:], 16)
    except ValueError:
        raise GasLineError(f"checksum {line[star + 1:]!r} is not hex") from None
    got = nmea_checksum(body)
    if got != want:
        raise GasLineError(f"checksum {want:02X} but the line sums to {got:02X}")
    try:
        fields = body.decode("ascii").split(",")
    except UnicodeDecodeError:
        raise GasLineError("non-ASCII bytes in line") from None
    kind = fields[0]
    if kind == "GAS":
        n = len(fields) - 5
        if not 1 <= n <= MAX_CHANNELS:
            raise GasLineError(f"GAS line with {n} channels (1..{MAX_CHANNELS} allowed)")
        seq = _int("seq", fields[1], 0, 65535)
        ms = _int("ms", fields[2], 0, 2**32 - 1)
        full = _int("full", fields[3], 1, 2**24)
        vref = _int("vref_mv", fields[4], 1, 60000)
        counts = tuple(_int(f"c{i}", f, 0, full) for i, f in enumerate(fields[5:]))
        return GasSample(seq, ms, full, vref / 1000.0, counts)
    if kind == "ID":
        if len(fields) != 5:
            raise GasLineError(f"ID line with {len(fields) - 1} fields, expected 4")
        return BridgeId(fields[1], fields[2], _int("channels", fields[3], 1, MAX_CHANNELS),
                        _int("rate_hz", fields[4], *RATE_RANGE))
    if kind == "OK" and len(fields) == 2:
        return Ack(fields[1])
    if kind == "ERR" and len(fields) >= 2:
        return Refused(",".join(fields[1:]))
    raise GasLineError(f"unknown line kind {kind!r}")


class GasLineParser:
    """Feed bytes from the bridge; get parsed events. Bad lines are counted and dropped."""

    def __init__(self, max_line: int = MAX_LINE) -> None:
        self.max_line = max_line
        self._buf = bytearray()
        self._discarding = False
        self.bad_lines = 0
        self.lost_samples = 0
        self.last_error = ""
        self._last_seq: int | None = None

    def feed(self, data: bytes) -> list:
        self._buf += data
        out = []
        while True:
            idx = self._buf.find(b"\n")
            if idx < 0:
                if len(self._buf) > self.max_line:
                    self._bad("line longer than %d bytes" % self.max_line)
                    self._buf.clear()
                    self._discarding = True
                break
            line = bytes(self._buf[:idx]).rstrip(b"\r")
            del self._buf[: idx + 1]
            if self._discarding:
                self._discarding = False
                continue
            if not line:
                continue
            try:
                ev = parse_line(line)
            except GasLineError as exc:
                self._bad(str(exc))
                continue
            if isinstance(ev, GasSample):
                if self._last_seq is not None:
                    self.lost_samples += (ev.seq - self._last_seq - 1) % 65536
                self._last_seq = ev.seq
            out.append(ev)
        return out

    def _bad(self, reason: str) -> None:
        self.bad_lines += 1
        self.last_error = reason


# ----------------------------------------------------------------- host commands

def cmd_id() -> bytes:
    return b"ID\n"


def cmd_rate(hz: int) -> bytes:
    if not isinstance(hz, int) or isinstance(hz, bool) or not RATE_RANGE[0] <= hz <= RATE_RANGE[1]:
        raise ConfigError("driver.gas.rate_hz", hz, f"must be an integer in {RATE_RANGE[0]}..{RATE_RANGE[1]}")
    return b"RATE %d\n" % hz


def cmd_stop() -> bytes:
    return b"STOP\n"


def cmd_go() -> bytes:
    return b"GO\n"


# ----------------------------------------------------------------- device side

def encode_sample(seq: int, device_ms: int, full_scale: int, vref_mv: int, counts) -> bytes:
    fields = ["GAS", str(seq % 65536), str(device_ms % 2**32), str(full_scale), str(vref_mv)]
    fields += [str(int(c)) for c in counts]
    return frame(",".join(fields))


def encode_id(name: str, firmware: str, channels: int, rate_hz: int) -> bytes:
    return frame(f"ID,{name},{firmware},{channels},{rate_hz}")


def encode_ok(command: str) -> bytes:
    return frame(f"OK,{command}")


def encode_err(reason: str) -> bytes:
    return frame(f"ERR,{reason}")
