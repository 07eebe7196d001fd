"""A job run every period on a background thread: the one start/stop and pacing that the
station's senders (heartbeat, wind) and the emulated world's real-time loop share."""

from __future__ import annotations

import threading
import time
from typing import Callable


class Periodic:
    """Calls `job()` every `period_s` seconds of wall time on a daemon thread named `name`.

    A call that ends after the next slot began is an overrun (counted): the next call follows at
    once and the schedule restarts from there, so a stalled process catches up by one call, not by
    a burst of the calls it missed."""

    def __init__(self, period_s: float, job: Callable[[], object], name: str):
        self.period_s = float(period_s)
        self.job = job
        self.name = name
        self.overruns = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            self.job()
            next_t += self.period_s
            delay = next_t - time.monotonic()
            if delay < 0:
                self.overruns += 1
                next_t = time.monotonic()
            elif self._stop.wait(delay):
                return

    def start(self) -> "Periodic":
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop calling and wait (up to timeout_s) for a call in progress to end."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None
