"""A serial device served on a pseudo-terminal, with unplug/replug and line-speed checks.

The device side holds the pty master; the host opens the slave path with pyserial like any tty.
`path` is a stable symlink (like /dev/serial/by-id/...) re-pointed at the new slave after a
replug, so a driver that reopens its configured path finds the device again.
The master shares the slave's termios, so the emulator sees the baud rate the host picked and can
ignore bytes sent at the wrong speed, as a real UART would turn them into garbage.
"""

from __future__ import annotations

import abc
import errno
import os
import select
import tempfile
import termios
import threading
import time
import tty

_SPEEDS = {getattr(termios, f"B{r}"): r for r in (300, 600, 1200, 2400, 4800, 9600, 19200, 38400,
                                                   57600, 115200, 230400)}


class PtyDevice(abc.ABC):
    """Subclasses implement on_bytes(data) and optionally tick(now); call write() to answer."""

    name = "device"
    tick_period_s = 0.01

    def __init__(self, link_dir: str | None = None, baudrate: int | None = None):
        self._own_dir = link_dir is None
        self.link_dir = link_dir or tempfile.mkdtemp(prefix="swarmd-pty-")
        self.path = os.path.join(self.link_dir, self.name)
        self.baudrate = baudrate  # None: accept any line speed (USB CDC-ACM devices)
        self.dropped_wrong_baud = 0
        self.bytes_dropped_out = 0
        self._lock = threading.RLock()
        self._master: int | None = None
        self._slave: int | None = None
        self._stop = threading.Event()
        self._plugged = threading.Event()
        self._create()
        self._thread = threading.Thread(target=self._loop, name=f"emu-{self.name}", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------ pty lifecycle
    def _create(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        with self._lock:
            self._master, self._slave = master, slave
            tmp = self.path + ".new"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(os.ttyname(slave), tmp)
            os.replace(tmp, self.path)
        self._plugged.set()

    def unplug(self) -> None:
        """The device vanishes: the host's reads fail and the path disappears."""
        with self._lock:
            self._plugged.clear()
            if os.path.lexists(self.path):
                os.unlink(self.path)
            for fd in (self._master, self._slave):
                if fd is not None:
                    os.close(fd)
            self._master = self._slave = None
        self.on_unplug()

    def replug(self) -> None:
        self._create()

    def on_unplug(self) -> None:
        """Reset device state as a power cycle would."""

    @property
    def plugged(self) -> bool:
        return self._plugged.is_set()

    def host_baudrate(self) -> int | None:
        with self._lock:
            if self._master is None:
                return None
            attrs = termios.tcgetattr(self._master)
        return _SPEEDS.get(attrs[4])

    def write(self, data: bytes) -> None:
        """Send to the host. Bytes the host is not reading (full buffer) are dropped, as on a UART.
        At the wrong line speed the host would see garbage: send bit-inverted bytes instead."""
        with self._lock:
            if self._master is None:
                return
            if self.baudrate is not None and self.host_baudrate() != self.baudrate:
                data = bytes(b ^ 0x5A for b in data)
            try:
                n = os.write(self._master, data)
                self.bytes_dropped_out += len(data) - n
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EIO):
                    raise
                self.bytes_dropped_out += len(data)

    # ------------------------------------------------------------ serving
    def _loop(self) -> None:
        next_tick = time.monotonic()
        while not self._stop.is_set():
            if not self._plugged.wait(0.05):
                continue
            with self._lock:
                master = self._master
            if master is None:
                continue
            timeout = max(0.0, next_tick - time.monotonic())
            try:
                ready, _, _ = select.select([master], [], [], min(timeout, 0.05))
            except (OSError, ValueError):
                continue  # unplugged under us
            if ready:
                with self._lock:  # unplug() may have closed it, and the number may now be another file's
                    try:
                        data = os.read(master, 4096) if self._master == master else b""
                    except OSError:
                        data = b""
                if data:
                    if self.baudrate is not None and self.host_baudrate() != self.baudrate:
                        self.dropped_wrong_baud += len(data)
                    else:
                        with self._lock:
                            self.on_bytes(data)
            now = time.monotonic()
            if now >= next_tick:
                with self._lock:
                    if self._master is not None:
                        self.tick(now)
                next_tick = max(next_tick + self.tick_period_s, now)

    @abc.abstractmethod
    def on_bytes(self, data: bytes) -> None:
        """Bytes the host wrote to the device (the device's protocol lives in the subclass)."""

    def tick(self, now: float) -> None:
        """Called every tick_period_s while plugged."""

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        if self._plugged.is_set():
            self.unplug()
        if self._own_dir:
            try:
                os.rmdir(self.link_dir)
            except OSError:
                pass
