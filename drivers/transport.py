"""A thin pyserial transport shared by the device drivers.

Ports are pyserial URLs (serial.serial_for_url): a device node (/dev/ttyUSB0), a pseudo-terminal,
or socket://host:port, loop:// and friends. Every I/O error becomes DriverFault("serial:<name>")
with a message a person can act on (permission denied, no such device, unplugged).
"""

from __future__ import annotations

import errno
import os
import threading
import time

import serial

from swarmd.driver import DriverFault


def no_such_device(port: str) -> str:
    return f"no such device {port}: is it plugged in? (see ls /dev/serial/by-id/)"


def explain_open_error(port: str, exc: BaseException) -> str:
    """One line telling the operator what went wrong when opening a port and what to do."""
    err = getattr(exc, "errno", None)
    text = str(exc)
    if err == errno.EACCES or "Permission denied" in text:
        return (f"permission denied on {port}: add your user to the 'dialout' group "
                f"(sudo usermod -aG dialout $USER, then log in again) or add a udev rule for the device")
    if err == errno.ENOENT or "No such file" in text or "could not open port" in text and "No such" in text:
        return no_such_device(port)
    if err == errno.EBUSY or "busy" in text.lower():
        return f"{port} is busy: another program has it open"
    return f"cannot open {port}: {text}"


class SerialTransport:
    """Byte pipe to one device. Thread-safe writes; reads from one reader thread."""

    def __init__(self, port: str, name: str, baudrate: int = 115200, read_timeout: float = 0.02,
                 write_timeout: float = 0.5):
        self.port = port
        self.name = name
        self.baudrate = baudrate
        self.read_timeout = read_timeout
        self.write_timeout = write_timeout
        self._ser: serial.SerialBase | None = None
        self._wlock = threading.Lock()
        self.bytes_in = 0
        self.bytes_out = 0
        self.write_timeouts = 0  # late (but complete) writes, see write()
        self._cancelled = threading.Event()

    @property
    def cause(self) -> str:
        return f"serial:{self.name}"

    @property
    def is_open(self) -> bool:
        return self._ser is not None and self._ser.is_open

    def open(self) -> None:
        try:
            self._ser = serial.serial_for_url(
                self.port, baudrate=self.baudrate, timeout=self.read_timeout,
                write_timeout=self.write_timeout, bytesize=8, parity="N", stopbits=1,
                xonxoff=False, rtscts=False, dsrdtr=False)
        except (serial.SerialException, OSError, ValueError) as exc:
            self._ser = None
            raise DriverFault(self.cause, explain_open_error(self.port, exc)) from None

    def exists(self) -> bool:
        """For device nodes: is the path there (after an unplug)? URLs always 'exist'."""
        return "://" in self.port or os.path.exists(self.port)

    def _require(self) -> serial.SerialBase:
        if self._ser is None:
            raise DriverFault(self.cause, f"{self.port} is not open")
        return self._ser

    def set_baudrate(self, rate: int) -> None:
        ser = self._require()
        try:
            ser.baudrate = rate
        except (serial.SerialException, OSError, ValueError) as exc:
            raise DriverFault(self.cause, f"cannot set {rate} baud on {self.port}: {exc}") from None
        self.baudrate = rate

    def cancel(self) -> None:
        """Make read() (and so drain() and every handshake waiting on it) raise DriverFault at once,
        until resume(): how close() stops a reader thread that is mid-handshake."""
        self._cancelled.set()

    def resume(self) -> None:
        self._cancelled.clear()

    def read(self, size: int = 4096) -> bytes:
        """What arrived (up to size bytes), waiting at most read_timeout; b'' when nothing came."""
        if self._cancelled.is_set():
            raise DriverFault(self.cause, f"reading {self.port} was cancelled (closing)")
        ser = self._require()
        try:
            waiting = ser.in_waiting
            data = ser.read(max(1, min(size, waiting)) if waiting else 1)
            if data and ser.in_waiting:
                data += ser.read(min(size - len(data), ser.in_waiting))
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            # TypeError/AttributeError: pyserial touching an fd that another thread closed
            raise DriverFault(self.cause, f"read from {self.port} failed ({exc}): unplugged?") from None
        self.bytes_in += len(data)
        return data

    def write(self, data: bytes) -> None:
        ser = self._require()
        with self._wlock:
            try:
                ser.write(data)
                ser.flush()
            except serial.SerialTimeoutException:
                # pyserial checks its deadline *after* os.write, so a descheduled process sees
                # "Write timeout" for a write that went out whole. An unplug raises EIO instead.
                self.write_timeouts += 1
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                raise DriverFault(self.cause, f"write to {self.port} failed ({exc}): unplugged?") from None
        self.bytes_out += len(data)

    def reset_input(self) -> None:
        try:
            self._require().reset_input_buffer()
        except (serial.SerialException, OSError) as exc:
            raise DriverFault(self.cause, f"flush of {self.port} failed ({exc})") from None

    def drain(self, quiet_s: float, max_s: float) -> bytes:
        """Read and return whatever arrives until `quiet_s` passes without data (at most max_s)."""
        got = bytearray()
        end = time.monotonic() + max_s
        last = time.monotonic()
        while time.monotonic() < end:
            chunk = self.read()
            now = time.monotonic()
            if chunk:
                got += chunk
                last = now
            elif now - last >= quiet_s:
                break
        return bytes(got)

    def close(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass
