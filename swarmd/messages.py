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
import re
import threading
from collections import Counter
from typing import Any, Callable

import msgpack

from swarmd.errors import BadMessage
from swarmd.keys import ID_PATTERN, robot_of

SCHEMA_VERSION = 1
#: Larger payloads are dropped before unpacking (a state is ~150 B, a sim observation ~3 KB).
MAX_PAYLOAD = {"sim_obs": 64 * 1024, "census": 64 * 1024, "default": 8 * 1024}

EVENT_KINDS = (
    "detection", "detection_lost", "fault", "fault_cleared", "estop", "start", "stop", "reset", "params",
    "peer_joined", "peer_lost", "hold", "resume", "shutdown", "overrun", "pose_fix", "clock_skew",
)
CONTROL_COMMANDS = ("start", "stop", "estop", "reset", "params")
#: what an ack acknowledges: a control command, or a pose fix
ACK_COMMANDS = CONTROL_COMMANDS + ("pose_fix",)
#: control / pose-fix ids and heartbeat sources: 1-64 characters of [A-Za-z0-9_.:-]
TOKEN_PATTERN = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")
#: fault names the agent and drivers share (events, status)
FAULT_NO_POSE_FIX = "no_pose_fix"  # the robot does not know where it is: it neither moves nor publishes state
FAULT_HEARTBEAT_LOST = "heartbeat_lost"  # no fresh heartbeat within agent.heartbeat_timeout_s
#: a heartbeat sender may publish at most this rarely (s)
HEARTBEAT_PERIOD_MAX_S = 10.0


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


def field_token(d: dict, name: str, *, required: bool = True) -> str | None:
    """An id or source name: 1-64 characters of [A-Za-z0-9_.:-]; when optional, nil means absent."""
    if not required and d.get(name) is None:
        return None
    v = field_str(d, name, required=required, max_len=64)
    if v is not None and not TOKEN_PATTERN.match(v):
        raise BadMessage("bad_field", f"{name} is not 1-64 characters of [A-Za-z0-9_.:-]")
    return v


def field_opt_num(d: dict, name: str, *, lo: float | None = None) -> float | None:
    """A number, or nil / absent (None)."""
    if d.get(name) is None:
        return None
    v = field_num(d, name)
    if lo is not None and v < lo:
        raise BadMessage("bad_field", f"{name}={v} is below {lo}")
    return v


def field_counts(d: dict, name: str) -> dict[str, int]:
    """A map label -> count >= 0 (at most 128 entries); absent is {}."""
    m = d.get(name, {})
    if not isinstance(m, dict) or len(m) > 128 or not all(
        isinstance(k, str) and len(k) <= 128 and isinstance(v, int) and not isinstance(v, bool) and v >= 0
        for k, v in m.items()
    ):
        raise BadMessage("bad_field", f"{name} must be a map of label -> count")
    return m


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
        "id": field_token(d, "id", required=False),
    }


def _ack(d: dict) -> dict:
    return {
        "robot": field_robot(d),
        "t": field_num(d, "t"),
        "id": field_token(d, "id"),
        "cmd": field_str(d, "cmd", choices=ACK_COMMANDS),
        "ok": field_bool(d, "ok"),
        "detail": field_str(d, "detail", required=False, max_len=256) or "",
    }


def _heartbeat(d: dict) -> dict:
    period = field_num(d, "period_s")
    if not 0.0 < period <= HEARTBEAT_PERIOD_MAX_S:
        raise BadMessage("bad_field", f"period_s={period} is not in (0, {HEARTBEAT_PERIOD_MAX_S:g}]")
    return {
        "t": field_num(d, "t"),
        "seq": field_int(d, "seq", lo=0),
        "source": field_token(d, "source"),
        "period_s": period,
        "estop": field_token(d, "estop", required=False),
    }


def _str_list(d: dict, name: str, n: int = 32, max_len: int = 128) -> list[str]:
    v = d.get(name, [])
    if not isinstance(v, (list, tuple)) or len(v) > n or not all(isinstance(x, str) and len(x) <= max_len for x in v):
        raise BadMessage("bad_field", f"{name} must be a list of at most {n} short strings")
    return list(v)


def _str_map(d: dict, name: str, n: int = 16) -> dict[str, str]:
    v = d.get(name, {})
    if not isinstance(v, dict) or len(v) > n or not all(
        isinstance(k, str) and len(k) <= 64 and isinstance(x, str) and len(x) <= 128 for k, x in v.items()
    ):
        raise BadMessage("bad_field", f"{name} must be a map of at most {n} short strings")
    return v


def _battery(d: dict) -> dict | None:
    b = d.get("battery")
    if b is None:
        return None
    if not isinstance(b, dict) or len(b) > 16:
        raise BadMessage("bad_field", "battery must be a map or nil")
    out = {}
    for k, v in b.items():
        if not isinstance(k, str) or len(k) > 32:
            raise BadMessage("bad_field", "battery keys must be short strings")
        if v is None or (isinstance(v, str) and len(v) <= 64):
            out[k] = v
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out[k] = float(v)
        else:
            raise BadMessage("bad_field", f"battery.{k} must be a finite number, a short string or nil")
    return out


def _status(d: dict) -> dict:
    # Fields after "drops" came with protocol 2; a status without them (an older agent) is valid.
    moving = d.get("moving_allowed")
    if moving is not None and not isinstance(moving, bool):
        raise BadMessage("bad_field", "moving_allowed must be true, false or nil")
    return {
        "robot": field_robot(d),
        "t": field_num(d, "t"),
        "running": field_bool(d, "running"),
        "estop": field_bool(d, "estop"),
        "overruns": field_int(d, "overruns", lo=0),
        "loops": field_int(d, "loops", lo=0),
        "drops": field_counts(d, "drops"),
        "wall_t": field_opt_num(d, "wall_t"),
        "faults": _str_list(d, "faults"),
        "moving_allowed": moving,
        "battery": _battery(d),
        "drivers": _str_map(d, "drivers"),
        "pose_source": field_str(d, "pose_source", required=False, max_len=64) or "",
        "last_heartbeat_age_s": field_opt_num(d, "last_heartbeat_age_s", lo=0.0),
        "last_wind_age_s": field_opt_num(d, "last_wind_age_s", lo=0.0),
        "clock_skew": field_counts(d, "clock_skew"),
    }


def _wind(d: dict) -> dict:
    return {"t": field_num(d, "t"), "wind": field_vec(d, "wind", 2),
            "source": field_token(d, "source", required=False)}


def _pose_fix(d: dict) -> dict:
    return {"t": field_num(d, "t"), "pose": field_vec(d, "pose", 3),
            "id": field_token(d, "id", required=False), "source": field_token(d, "source", required=False)}


#: the most cells a census may list
MAX_CENSUS_CELLS = 4096


def _census(d: dict) -> dict:
    cells = d.get("cells")
    if not isinstance(cells, list) or len(cells) > MAX_CENSUS_CELLS:
        raise BadMessage("bad_field", "cells must be a list of [cx, cy, n]")
    out = {}
    for item in cells:
        if (not isinstance(item, list) or len(item) != 3
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in item)
                or item[2] < 0 or max(abs(item[0]), abs(item[1])) > 2**40):
            raise BadMessage("bad_field", "cells must be a list of [cx, cy, n]")
        out[(item[0], item[1])] = item[2]
    return {"tick": field_int(d, "tick", lo=0), "cells": out}


VALIDATORS: dict[str, Callable[[dict], dict]] = {
    "state": _state,
    "census": _census,
    "event": _event,
    "control": _control,
    "status": _status,
    "wind": _wind,
    "pose_fix": _pose_fix,
    "ack": _ack,
    "heartbeat": _heartbeat,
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


def receive_own(kind: str, sample, drops: DropCounter) -> dict[str, Any] | None:
    """receive_sample() of a message a robot publishes under its own keys (state, event, status,
    ack): None, counted as `KIND:key_mismatch`, unless the robot the key names is the robot the
    message names. Nobody may speak for another robot: the one check every receiver makes."""
    msg = receive_sample(kind, sample, drops)
    if msg is None:
        return None
    if robot_of(str(sample.key_expr)) != msg.get("robot"):
        drops.add(f"{kind}:key_mismatch")
        return None
    return msg
