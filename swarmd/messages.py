"""Wire messages: msgpack maps with a schema version, validated on receipt.

Every message on a swarmd key is a msgpack map carrying ``"v": SCHEMA_VERSION``. Receivers call
`unpack(kind, payload)`, which returns a plain dict of checked, typed fields or raises
`BadMessage(cause)`; `receive()` / `receive_sample()` count the cause in a `DropCounter` and
return None instead. Nothing a peer sends can raise anything else. The `field_*` checkers are
public so that other wire formats (drivers/sim_protocol.py) validate the same way.
docs/protocol.md lists every kind and field.
"""

from __future__ import annotations

import math
import threading
from collections import Counter
from typing import Any, Callable

import msgpack

from swarmd.errors import BadMessage
from swarmd.keys import ID_PATTERN

SCHEMA_VERSION = 1
#: Larger payloads are dropped before unpacking (a state is ~150 B, a sim observation ~3 KB).
MAX_PAYLOAD = {"sim_obs": 64 * 1024, "default": 8 * 1024}

EVENT_KINDS = (
    "detection", "detection_lost", "fault", "fault_cleared", "estop", "start", "stop", "reset", "params",
    "peer_joined", "peer_lost", "hold", "resume", "shutdown", "overrun",
)
CONTROL_COMMANDS = ("start", "stop", "estop", "reset", "params")


class DropCounter:
    """Thread-safe counts of dropped messages by cause (callbacks run on Zenoh threads)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: Counter[str] = Counter()

    def add(self, cause: str, n: int = 1) -> None:
        with self._lock:
            self._counts[cause] += n

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(sorted(self._counts.items()))

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self._counts.values())


# ---- field checkers: each returns the clean value or raises BadMessage("bad_field", name)


def field_num(d: dict, name: str, *, required: bool = True, default: float | None = None) -> float | None:
    if name not in d:
        if required:
            raise BadMessage("missing_field", name)
        return default
    v = d[name]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise BadMessage("bad_field", f"{name} is {type(v).__name__}, not a number")
    v = float(v)
    if not math.isfinite(v):
        raise BadMessage("non_finite", name)
    return v


def field_int(d: dict, name: str, *, required: bool = True, default: int | None = None, lo: int = -(2**62)) -> int | None:
    if name not in d:
        if required:
            raise BadMessage("missing_field", name)
        return default
    v = d[name]
    if isinstance(v, bool) or not isinstance(v, int):
        raise BadMessage("bad_field", f"{name} is {type(v).__name__}, not an integer")
    if v < lo or v > 2**62:
        raise BadMessage("bad_field", f"{name}={v} out of range")
    return v


def field_vec(d: dict, name: str, n: int, *, required: bool = True) -> list[float] | None:
    if name not in d:
        if required:
            raise BadMessage("missing_field", name)
        return None
    v = d[name]
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise BadMessage("bad_field", f"{name} must be a list of {n} numbers")
    out = []
    for x in v:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise BadMessage("bad_field", f"{name} holds a {type(x).__name__}")
        x = float(x)
        if not math.isfinite(x):
            raise BadMessage("non_finite", name)
        out.append(x)
    return out


def field_str(d: dict, name: str, *, required: bool = True, choices=None, max_len: int = 256) -> str | None:
    if name not in d:
        if required:
            raise BadMessage("missing_field", name)
        return None
    v = d[name]
    if not isinstance(v, str) or len(v) > max_len:
        raise BadMessage("bad_field", f"{name} must be a string of at most {max_len} characters")
    if choices is not None and v not in choices:
        raise BadMessage("bad_field", f"{name}={v!r} is not one of {', '.join(choices)}")
    return v


def field_bool(d: dict, name: str, *, required: bool = True, default: bool = False) -> bool:
    if name not in d:
        if required:
            raise BadMessage("missing_field", name)
        return default
    v = d[name]
    if not isinstance(v, bool):
        raise BadMessage("bad_field", f"{name} must be true or false")
    return v


def field_robot(d: dict) -> str:
    r = field_str(d, "robot", max_len=64)
    if not ID_PATTERN.match(r):
        raise BadMessage("bad_field", "robot id is not [A-Za-z0-9_-]{1,64}")
    return r


# ---- per-kind validators


def _state(d: dict) -> dict:
    return {
        "robot": field_robot(d),
        "seq": field_int(d, "seq", lo=0),
        "tick": field_int(d, "tick", required=False, default=-1, lo=-1),
        "t": field_num(d, "t"),
        "pose": field_vec(d, "pose", 3),
        "wind": field_vec(d, "wind", 2),
        "gas": field_num(d, "gas"),
        "detection": field_bool(d, "detection"),
    }


def _event(d: dict) -> dict:
    return {
        "robot": field_robot(d),
        "t": field_num(d, "t"),
        "kind": field_str(d, "kind", choices=EVENT_KINDS),
        "detail": field_str(d, "detail", required=False, max_len=1024) or "",
    }


def _params(d: dict) -> dict:
    p = d.get("params", {})
    if not isinstance(p, dict) or len(p) > 64:
        raise BadMessage("bad_field", "params must be a map of at most 64 entries")
    for k, v in p.items():
        if not isinstance(k, str) or len(k) > 64:
            raise BadMessage("bad_field", "params keys must be short strings")
        if isinstance(v, float) and not math.isfinite(v):
            raise BadMessage("non_finite", f"params.{k}")
        if not (v is None or isinstance(v, (bool, int, float, str))):
            raise BadMessage("bad_field", f"params.{k} must be a scalar")
    return p


def _control(d: dict) -> dict:
    return {
        "cmd": field_str(d, "cmd", choices=CONTROL_COMMANDS),
        "t": field_num(d, "t", required=False, default=0.0),
        "trial": field_str(d, "trial", required=False, max_len=128),
        "params": _params(d),
    }


def _status(d: dict) -> dict:
    drops = d.get("drops", {})
    if not isinstance(drops, dict) or len(drops) > 128 or not all(
        isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool) and v >= 0 for k, v in drops.items()
    ):
        raise BadMessage("bad_field", "drops must be a map of cause -> count")
    return {
        "robot": field_robot(d),
        "t": field_num(d, "t"),
        "running": field_bool(d, "running"),
        "estop": field_bool(d, "estop"),
        "overruns": field_int(d, "overruns", lo=0),
        "loops": field_int(d, "loops", lo=0),
        "drops": drops,
    }


def _wind(d: dict) -> dict:
    return {"t": field_num(d, "t"), "wind": field_vec(d, "wind", 2)}


def _pose_fix(d: dict) -> dict:
    return {"t": field_num(d, "t"), "pose": field_vec(d, "pose", 3)}


VALIDATORS: dict[str, Callable[[dict], dict]] = {
    "state": _state,
    "event": _event,
    "control": _control,
    "status": _status,
    "wind": _wind,
    "pose_fix": _pose_fix,
}


def pack(kind: str, body: dict) -> bytes:
    """Encode a message of `kind` (validated first, so we never send what we would refuse)."""
    msg = dict(body)
    msg["v"] = SCHEMA_VERSION
    if kind in VALIDATORS:
        VALIDATORS[kind](msg)
    return msgpack.packb(msg, use_bin_type=True)


def unpack_map(payload: bytes, kind: str = "default") -> dict:
    """msgpack bytes -> dict with the right schema version, or BadMessage."""
    limit = MAX_PAYLOAD.get(kind, MAX_PAYLOAD["default"])
    if len(payload) > limit:
        raise BadMessage("too_large", f"{len(payload)} bytes > {limit}")
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several types (ExtraData, FormatError, ValueError...)
        raise BadMessage("not_msgpack", type(exc).__name__) from None
    if not isinstance(msg, dict):
        raise BadMessage("not_a_map", type(msg).__name__)
    v = msg.get("v")
    if v != SCHEMA_VERSION:
        raise BadMessage("bad_version", repr(v)[:32])
    return msg


def unpack(kind: str, payload: bytes) -> dict:
    """Decode and validate a message of `kind`; raises BadMessage(cause) and nothing else."""
    msg = unpack_map(payload, kind)
    try:
        return VALIDATORS[kind](msg)
    except BadMessage:
        raise
    except Exception as exc:  # defensive: a validator bug must not crash a receiver
        raise BadMessage("invalid", type(exc).__name__) from None


def receive(kind: str, payload: bytes, drops: DropCounter) -> dict[str, Any] | None:
    """unpack() that counts a bad message under its cause and returns None instead of raising."""
    try:
        return unpack(kind, payload)
    except BadMessage as exc:
        drops.add(f"{kind}:{exc.cause}")
        return None


def receive_sample(kind: str, sample, drops: DropCounter) -> dict[str, Any] | None:
    """receive() on a Zenoh sample (its payload read defensively): the one way callbacks decode."""
    try:
        payload = sample.payload.to_bytes()
    except Exception:
        drops.add(f"{kind}:bad_payload")
        return None
    return receive(kind, payload, drops)
