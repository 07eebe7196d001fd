"""SerialDevice: the one base class of the threaded serial drivers (Roomba, URG, gas bridge,
serial anemometer). It owns what they share, so that each driver keeps only its protocol:

* the transport (drivers/transport.py) and one reader thread feeding `on_data()`;
* connecting: `open()` connects now and raises DriverFault saying what is wrong (bring-up,
  `swarm probe`); `open_retrying()` never fails because the device is absent or fails its
  handshake: the device is reported `missing` and the reader thread keeps trying until it
  appears (`wait_attempted()` waits for the first try);
* reconnecting after an unplug: the thread polls for the port path every `retry_s` and runs
  the whole `setup()` again once it is back; attempts that fail (a port that is there but does
  not answer) back off, doubling up to `retry_max_s`;
* the newest-sample slot with its arrival time (`publish()`, `latest()`, `age()`);
* the link state and its faults: `status()` is one of

      ok            linked, newest sample younger than stale_after_s
      stale         linked, but no sample, or the newest is older than stale_after_s
      missing       never linked since open_retrying(): absent, asleep, or failing its handshake
      reconnecting  was linked, then an I/O error (unplug); retrying
      closed        not started, or closed

  and `faults()` names them `missing:<dev>`, `serial:<dev>` (reconnecting), `stale:<dev>`
  (also listed while reconnecting once the newest sample is too old);
* an idempotent `close()`: stop the thread, `goodbye()` (e.g. stop the stream), close the port.

Subclasses implement `setup()` (bring the device up on a freshly opened port: identify,
configure, start streaming; raise DriverFault if it does not answer) and `on_data(data, now)`
(parse what the reader read; call `publish()` with each new sample). They may override
`on_link()` (reset parsers before a new link), `on_lost()` and `goodbye()`.
"""

from __future__ import annotations

import abc
import logging
import threading
import time
from typing import Any

from swarmd.errors import DriverFault, RemoteProtocolError
from drivers.transport import SerialTransport, no_such_device

log = logging.getLogger("drivers.device")

#: the values of SerialDevice.status(), best first
STATUSES = ("ok", "stale", "missing", "reconnecting", "closed")


class SerialDevice(abc.ABC):
    #: first wait after losing the link, and the poll period while the port path is absent
    retry_s: float = 0.3
    #: ceiling of the back-off between connection attempts that fail
    retry_max_s: float = 5.0
    #: how long close() waits for the reader thread
    join_s: float = 2.0

    def __init__(self, port: str, name: str, baudrate: int, stale_after_s: float):
        self.name = name
        self.transport = SerialTransport(port, name, baudrate)
        self.stale_after_s = float(stale_after_s)
        self.last_error = ""  # why the last connection attempt failed (empty once linked)
        self.attempts = 0  # connections tried (the port opened or not)
        self.connects = 0  # successful setups
        self.reconnects = 0  # ... of them after a lost link
        self._slot: tuple[Any, float] | None = None  # (sample, arrival time), replaced whole
        self._stop = threading.Event()
        self._attempted = threading.Event()  # the first connection attempt has finished
        self._thread: threading.Thread | None = None
        self._linked = False  # the port is open and setup() succeeded
        self._ever_linked = False
        self._running = False

    @property
    def port(self) -> str:
        return self.transport.port

    # ------------------------------------------------------------ protocol (subclasses)
    @abc.abstractmethod
    def setup(self) -> None:
        """On a freshly opened port: bring the device up (identify, configure, start streaming).
        Raises DriverFault naming what did not answer."""

    @abc.abstractmethod
    def on_data(self, data: bytes, now: float) -> None:
        """Bytes the reader thread read (possibly empty). A DriverFault raised here drops the link."""

    def on_link(self) -> None:
        """Before setup() on a new link: reset parsers and per-link state."""

    def goodbye(self) -> None:
        """Last words on an open port before close() (stop a stream, hand control back)."""

    # ------------------------------------------------------------ connecting
    def connect(self) -> None:
        """Open the port and run setup(); on failure the port is closed again and DriverFault raised."""
        self.attempts += 1
        self.transport.open()
        try:
            self.on_link()
            self.setup()
        except DriverFault:
            self.transport.close()
            raise
        except RemoteProtocolError as exc:  # e.g. a command refused with an error status
            self.transport.close()
            raise DriverFault(self.name, f"{self.port} failed its setup: {exc}") from None
        self._linked = True
        self.last_error = ""
        self.connects += 1
        if self._ever_linked:
            self.reconnects += 1
        self._ever_linked = True

    def open(self) -> None:
        """Connect now (raises DriverFault with what to check), then read on a thread."""
        if self._running:
            return
        self._stop.clear()
        self.connect()
        self._attempted.set()
        self._spawn()

    def open_retrying(self) -> None:
        """Connect on the reader thread and keep trying until the device is there; never raises
        for a missing or silent device. wait_attempted() waits for the first try."""
        if self._running:
            return
        self._stop.clear()
        self._attempted.clear()
        self._spawn()

    def wait_attempted(self, timeout: float) -> bool:
        """Wait until the first connection attempt after open_retrying() has finished; True if linked."""
        self._attempted.wait(timeout)
        return self._linked

    def _spawn(self) -> None:
        self._running = True
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-reader", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        backoff = self.retry_s
        while not self._stop.is_set():
            if not self._linked:
                if not self.transport.exists():
                    self._note_failure(no_such_device(self.port))
                    self._attempted.set()  # nothing to try: the port path is not there
                    self._stop.wait(self.retry_s)
                    continue
                try:
                    self.connect()
                except DriverFault as exc:
                    self._note_failure(exc.detail or str(exc))
                    self._attempted.set()
                    if self._stop.wait(backoff):
                        break
                    backoff = min(2 * backoff, self.retry_max_s)
                    continue
                self._attempted.set()
                backoff = self.retry_s
                log.info("%s linked on %s", self.name, self.port)
                continue
            try:
                data = self.transport.read()
                self.on_data(data, time.monotonic())
            except (DriverFault, RemoteProtocolError) as exc:
                if self._stop.is_set():
                    break
                self._lost(exc)
            except Exception as exc:  # a bug in a parser must not end the reader: relink, resetting it
                log.exception("%s reader failed", self.name)
                self._lost(exc)

    def _note_failure(self, reason: str) -> None:
        if reason != self.last_error:
            log.warning("%s not available: %s", self.name, reason)
        self.last_error = reason

    def _lost(self, exc: Exception) -> None:
        self.last_error = getattr(exc, "detail", "") or str(exc) or type(exc).__name__
        self._linked = False
        self.transport.close()
        log.warning("%s lost: %s", self.name, self.last_error)
        self.on_lost()
        self._stop.wait(self.retry_s)

    def on_lost(self) -> None:
        """On the reader thread, right after the link dropped (the port is closed)."""

    # ------------------------------------------------------------ the newest sample
    def publish(self, sample: Any, now: float) -> None:
        """Make `sample` (arrived at monotonic time `now`) the newest one."""
        self._slot = (sample, now)

    def latest(self):
        """The newest sample, or None before the first."""
        slot = self._slot
        return None if slot is None else slot[0]

    def sample_time(self) -> float | None:
        """Monotonic arrival time of the newest sample, or None."""
        slot = self._slot
        return None if slot is None else slot[1]

    def age(self, now: float | None = None) -> float | None:
        """Seconds since the newest sample arrived, or None before the first."""
        t = self.sample_time()
        if t is None:
            return None
        return (time.monotonic() if now is None else now) - t

    def is_stale(self, now: float | None = None) -> bool:
        age = self.age(now)
        return age is None or age > self.stale_after_s

    # ------------------------------------------------------------ state and faults
    @property
    def linked(self) -> bool:
        return self._linked

    def status(self, now: float | None = None) -> str:
        if not self._running:
            return "closed"
        if not self._linked:
            return "reconnecting" if self._ever_linked else "missing"
        return "stale" if self.is_stale(now) else "ok"

    def faults(self, now: float | None = None) -> tuple[str, ...]:
        """The link's faults: missing:<dev>, or serial:<dev> and/or stale:<dev>."""
        status = self.status(now)
        if status in ("missing", "closed"):
            return (f"missing:{self.name}",)
        out = [self.transport.cause] if status == "reconnecting" else []
        if self.is_stale(now):
            out.append(f"stale:{self.name}")
        return tuple(out)

    # ------------------------------------------------------------ closing
    def close(self) -> None:
        """Stop the reader thread, say goodbye, close the port. Idempotent; never raises."""
        self._stop.set()
        self.transport.cancel()  # a handshake in progress on the reader thread gives up at once
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=self.join_s)
        self.transport.resume()
        try:
            if self.transport.is_open:
                self.goodbye()
        except DriverFault:
            pass
        self.transport.close()
        self._linked = False
        self._running = False
