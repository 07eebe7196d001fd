"""The systemd notification protocol (sd_notify), without libsystemd.

A service with `Type=notify` tells systemd it is ready by sending "READY=1" as one datagram to the
AF_UNIX socket named in $NOTIFY_SOCKET; with `WatchdogSec=` it must then send "WATCHDOG=1" more
often than $WATCHDOG_USEC, or systemd kills and (with Restart=on-failure) restarts it. A socket name
starting with '@' lives in the Linux abstract namespace (the '@' stands for a leading NUL byte).

Nothing here raises: outside systemd (no $NOTIFY_SOCKET) every call is a cheap no-op returning False.
"""

from __future__ import annotations

import os
import socket
import time

__all__ = ["notify", "ready", "stopping", "status", "watchdog", "watchdog_period_s", "WatchdogFeeder"]


def _address(name: str) -> str | bytes | None:
    if not name:
        return None
    if name.startswith("@"):
        return b"\0" + name[1:].encode()
    if name.startswith("/"):
        return name
    return None  # vsock and other forms are not used by our units


def notify(state: str) -> bool:
    """Send one notification, e.g. "READY=1" or "WATCHDOG=1\\nSTATUS=running".

    Returns True when the datagram was sent, False when there is no (usable) $NOTIFY_SOCKET.
    """
    address = _address(os.environ.get("NOTIFY_SOCKET", ""))
    if address is None:
        return False
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
            sock.sendto(state.encode(), address)
    except OSError:
        return False
    return True


def ready(status_text: str | None = None) -> bool:
    """Tell systemd start-up is complete (and optionally what the service is doing)."""
    return notify("READY=1" + (f"\nSTATUS={status_text}" if status_text else ""))


def stopping(status_text: str | None = None) -> bool:
    """Tell systemd an orderly shutdown has begun (it then waits TimeoutStopSec)."""
    return notify("STOPPING=1" + (f"\nSTATUS={status_text}" if status_text else ""))


def status(status_text: str) -> bool:
    """Free-form one-line status shown by `systemctl status`."""
    return notify(f"STATUS={status_text}")


def watchdog() -> bool:
    """Feed the watchdog once."""
    return notify("WATCHDOG=1")


def watchdog_period_s() -> float | None:
    """The watchdog timeout systemd set for this process, in seconds, or None when there is none.

    $WATCHDOG_PID, when present, names the process the watchdog is meant for; a child that
    inherited the environment must not feed its parent's watchdog.
    """
    usec = os.environ.get("WATCHDOG_USEC", "")
    pid = os.environ.get("WATCHDOG_PID", "")
    if pid and pid != str(os.getpid()):
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    return value / 1e6 if value > 0 else None


class WatchdogFeeder:
    """Feed the watchdog from a loop that runs much faster than the timeout (e.g. a 10 Hz control loop).

    `tick()` is cheap to call every iteration: it sends WATCHDOG=1 at most once per half timeout, as
    sd_watchdog_enabled(3) recommends. Call it only where the loop has proved it is healthy (after a
    successful observe/act), so a stuck loop stops feeding and systemd restarts the service.
    """

    def __init__(self, period_s: float | None = None, clock=time.monotonic):
        self.period_s = watchdog_period_s() if period_s is None else period_s
        self._clock = clock
        self._last = -float("inf")
        self.sent = 0

    @property
    def enabled(self) -> bool:
        return bool(self.period_s)

    def tick(self) -> bool:
        """Feed if half the period has passed since the last feed; True when a datagram went out."""
        if not self.period_s:
            return False
        now = self._clock()
        if now - self._last < self.period_s / 2:
            return False
        self._last = now
        if watchdog():
            self.sent += 1
            return True
        return False
