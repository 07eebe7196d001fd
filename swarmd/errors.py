"""The project's one error tree, and the one translator from pydantic errors to it.

    SwarmdError                 every error this project raises on purpose
    ├── ConfigError             the local side: a bad config value, CLI argument or file
    ├── RemoteProtocolError     a peer or device broke its protocol (a frame, a reply)
    │   └── BadMessage          a received Zenoh message that is not valid (counted, dropped)
    ├── DriverFault             a fault in the robot's body (serial error, bump, stale sensor)
    └── StopCampaign            the operator asked to stop a campaign (trials not done stay pending)

Errors that come from the local side are kept apart from errors caused by a peer or a device
(after h11's LocalProtocolError / RemoteProtocolError split).
"""

from __future__ import annotations

from typing import Any


class SwarmdError(Exception):
    """Base class of every error this project raises on purpose."""


class ConfigError(SwarmdError, ValueError):
    """A configuration value or CLI argument is invalid. The message names the field and value."""

    def __init__(self, field: str, value, reason: str):
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field}={value!r}: {reason}")


class RemoteProtocolError(SwarmdError):
    """A peer or device sent something that breaks the protocol (message, frame, reply)."""


class BadMessage(RemoteProtocolError):
    """A received message that is not valid; `cause` is a short counter label."""

    def __init__(self, cause: str, detail: str = ""):
        super().__init__(f"{cause}: {detail}" if detail else cause)
        self.cause = cause
        self.detail = detail


class DriverFault(SwarmdError):
    """A fault in the body (serial error, bump, cliff, stale sensor...). The agent stops the wheels.

    `cause` is a short machine-readable name used in events and drop counters.
    """

    def __init__(self, cause: str, detail: str = ""):
        self.cause = cause
        self.detail = detail
        super().__init__(f"{cause}: {detail}" if detail else cause)


class StopCampaign(SwarmdError):
    """The operator asked to stop; trials not done stay pending for `swarm trials resume`."""


# ---------------------------------------------------------------------------- pydantic -> ConfigError


def dotted_path(loc, origin: str | None = None) -> str:
    """('swarm', 'd1_m', 2) -> 'swarm.d1_m[2]', with `origin` in front when given."""
    text = origin or ""
    for part in loc:
        if isinstance(part, int):
            text += f"[{part}]"
        elif part not in ("", None):
            text += ("." if text else "") + str(part)
    return text


def _lookup(data: Any, loc) -> Any:
    cur = data
    for part in loc:
        try:
            cur = cur[part]
        except (KeyError, IndexError, TypeError):
            return None
    return cur


def _clean_loc(loc) -> tuple:
    """Drop the entries pydantic adds for union members and wrapped validators."""
    out = []
    for part in loc:
        if isinstance(part, str) and (part.startswith("function-") or "[" in part
                                      or part in ("float", "str", "int", "bool")):
            continue
        out.append(part)
    return tuple(out)


def config_error(exc, data: Any = None, origin: str | None = None) -> ConfigError:
    """The first error of a pydantic ValidationError as a ConfigError naming the dotted field.

    A validator may raise ConfigError(field, value, reason) with `field` relative to the model it
    checks; it is appended to the model's own path. `data` (the input mapping) supplies the value
    when pydantic reports none; `origin` is put in front ("control", "driver", ...).
    """
    err = exc.errors(include_url=False)[0]
    loc = _clean_loc(err.get("loc", ()))
    inner = (err.get("ctx") or {}).get("error")
    if isinstance(inner, ConfigError):
        field = inner.field or ""
        if loc and field == str(loc[-1]):
            field = ""
        base = dotted_path(loc, origin)
        if field.startswith("["):
            full = base + field
        elif field:
            full = f"{base}.{field}" if base else field
        else:
            full = base
        return ConfigError(full or origin or "config", inner.value, inner.reason)
    reason = str(err.get("msg", "invalid value")).removeprefix("Value error, ")
    value = err.get("input", None)
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        reason = "unknown field"
    elif kind == "missing":
        reason, value = "is required", None
    if isinstance(value, dict) and loc and data is not None:
        value = _lookup(data, loc)
    return ConfigError(dotted_path(loc, origin) or origin or "config", value, reason)
