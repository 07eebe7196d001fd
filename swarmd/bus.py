"""Opening Zenoh sessions and declaring the project's publishers the same way everywhere."""

from __future__ import annotations

import zenoh

from swarmd.errors import ConfigError
from swarmd.zenoh_config import ZenohSettings, open_message, to_zenoh_config

MSGPACK = zenoh.Encoding("application/msgpack")


def open_session(settings: ZenohSettings) -> "zenoh.Session":
    """Open a session from validated settings; a refused or unreachable endpoint is a ConfigError."""
    cfg = to_zenoh_config(settings)
    try:
        return zenoh.open(cfg)
    except Exception as exc:  # ZError: unreachable router, refused credentials, bad TLS files
        where = ",".join(settings.connect or settings.listen) or settings.mode
        raise ConfigError("zenoh", where, f"cannot open a Zenoh session: {open_message(exc)}") from None


def publisher(session, key: str, *, express: bool = True, drop: bool = False, high: bool = False):
    """A msgpack publisher. `drop` picks CongestionControl.DROP (telemetry that may be lost)."""
    return session.declare_publisher(
        key,
        encoding=MSGPACK,
        congestion_control=zenoh.CongestionControl.DROP if drop else zenoh.CongestionControl.BLOCK,
        priority=zenoh.Priority.REAL_TIME if high else zenoh.Priority.DATA,
        express=express,
    )
