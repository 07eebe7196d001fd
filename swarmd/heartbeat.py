"""The dead-man heartbeat (docs/protocol.md#heartbeat): both sides of it.

`HeartbeatSender` runs in the supervisor, `swarm heartbeat`, `swarm wind` and the emulated-devices
sim: it publishes {t, seq, source, period_s[, estop]} on swarm/<s>/heartbeat every period_s.
`seq` is the sender's count of periods since it started (its monotonic clock, in periods), so
`seq * period_s` is the sender's elapsed time whatever its wall clock does.

`HeartbeatMonitor` is the robot's side. A heartbeat is *fresh* when its seq is above the last one
accepted from that source, and it was sent at most timeout_s ago. "When it was sent" is judged
without synchronised clocks: for each source the monitor keeps the smallest
(receive time - seq * period_s) seen over the last 30 s (the fastest transit), and a heartbeat
whose own value exceeds it by d was delivered d seconds later than the fastest one. A robot moves
only while the freshest heartbeat it holds was sent within timeout_s. So a heartbeat that a
retransmitting TCP link delivers seconds late keeps nobody moving, a replayed or reordered one
(older seq) changes nothing, and a malformed one is dropped before it reaches the monitor.

The sender also carries the swarm's e-stop latch: after it sees an e-stop with an id on
swarm/<s>/control, and until a `start` there, its heartbeats say `estop: <id>`. A robot that never
saw that id (its link was down when the e-stop went out) e-stops on hearing it. A heartbeat never
releases an e-stop.
"""

from __future__ import annotations

import math
import os
import re
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field

from swarmd import keys
from swarmd.bus import publisher
from swarmd.errors import ConfigError
from swarmd.messages import HEARTBEAT_PERIOD_MAX_S, DropCounter, pack, receive_sample
from swarmd.periodic import Periodic

#: the fastest transit of each source is taken over this window (s)
TRANSIT_WINDOW_S = 30.0
#: a source silent this long is forgotten: a restarted sender reusing its name is heard again
FORGET_AFTER_S = 10.0
MAX_SOURCES = 32


def default_source(role: str) -> str:
    """A sender name unique to this process: role-host-pid (1-64 of [A-Za-z0-9_.:-])."""
    host = re.sub(r"[^A-Za-z0-9_.-]", "-", socket.gethostname())[:24] or "host"
    return f"{role}-{host}-{os.getpid()}"[:64]


@dataclass
class _Source:
    period_s: float
    last_seq: int
    last_fresh: float
    transits: deque = field(default_factory=deque)  # (receive time, lag), lags increasing: a sliding minimum


class HeartbeatMonitor:
    """Which heartbeats count, and whether one was sent within timeout_s. Thread-safe."""

    def __init__(self, timeout_s: float):
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ConfigError("heartbeat_timeout_s", timeout_s, "must be a number > 0")
        self.timeout_s = float(timeout_s)
        self._lock = threading.Lock()
        self._sources: dict[str, _Source] = {}
        self._sent_at: float | None = None  # estimated send time of the freshest heartbeat (our monotonic clock)
        self.last_source: str | None = None

    def offer(self, hb: dict, now: float | None = None) -> str:
        """Judge a validated heartbeat: 'fresh', 'stale' (seq not above the source's last one) or
        'late' (sent more than timeout_s before it arrived). Only 'fresh' ones keep a robot moving."""
        now = time.monotonic() if now is None else now
        name, seq, period = hb["source"], int(hb["seq"]), float(hb["period_s"])
        with self._lock:
            src = self._sources.get(name)
            if src is not None and (now - src.last_fresh > FORGET_AFTER_S or src.period_s != period):
                src = None  # a restarted sender, or one that changed its period: start afresh
            if src is not None and seq <= src.last_seq:
                return "stale"
            if src is None:
                if len(self._sources) >= MAX_SOURCES:
                    del self._sources[min(self._sources, key=lambda k: self._sources[k].last_fresh)]
                src = self._sources[name] = _Source(period, seq, now)
            lag = now - seq * period
            q = src.transits
            while q and q[-1][1] >= lag:
                q.pop()
            q.append((now, lag))
            while q[0][0] < now - TRANSIT_WINDOW_S:
                q.popleft()
            src.last_seq = seq
            delay = lag - q[0][1]
            if delay > self.timeout_s:
                return "late"
            src.last_fresh = now
            sent = now - delay
            if self._sent_at is None or sent > self._sent_at:
                self._sent_at = sent
                self.last_source = name
            return "fresh"

    def age(self, now: float | None = None) -> float | None:
        """Seconds since the freshest heartbeat was sent (None: none heard yet)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            return None if self._sent_at is None else max(0.0, now - self._sent_at)

    def alive(self, now: float | None = None) -> bool:
        age = self.age(now)
        return age is not None and age <= self.timeout_s


class HeartbeatSender:
    """Publishes the heartbeat every period_s from a thread, with the swarm's e-stop latch.

        hb = HeartbeatSender(session, "lab", source=default_source("supervisor")).start()
        ...
        hb.stop()
    """

    def __init__(self, session, swarm_id: str, source: str | None = None, period_s: float = 0.2,
                 estop: str | None = None):
        if not (math.isfinite(period_s) and 0 < period_s <= HEARTBEAT_PERIOD_MAX_S):
            raise ConfigError("heartbeat period", period_s, f"must be in (0, {HEARTBEAT_PERIOD_MAX_S:g}] s")
        self.swarm = keys.check_id("swarm_id", swarm_id)
        self.source = source or default_source("heartbeat")
        self.period_s = float(period_s)
        self.estop = estop  # the latched e-stop id, or None
        self.sent = 0
        self.drops = DropCounter()
        self._seq = -1
        self._t0 = time.monotonic()
        self._loop = Periodic(self.period_s, self.beat, "heartbeat")
        self._pub = publisher(session, keys.heartbeat(swarm_id), drop=True, high=True)
        pack("heartbeat", self._body(0))  # a bad source name fails here, not in the thread
        self._sub = session.declare_subscriber(keys.control(swarm_id), self._on_control)

    def _on_control(self, sample) -> None:
        msg = receive_sample("control", sample, self.drops)
        if msg is None:
            return
        if msg["cmd"] == "estop" and msg["id"]:
            self.estop = msg["id"]
        elif msg["cmd"] == "start":
            self.estop = None

    def _body(self, seq: int) -> dict:
        body = {"t": time.time(), "seq": seq, "source": self.source, "period_s": self.period_s}
        if self.estop:
            body["estop"] = self.estop
        return body

    def beat(self) -> None:
        """Publish one heartbeat now (seq: whole periods since start, always increasing)."""
        self._seq = max(self._seq + 1, int((time.monotonic() - self._t0) / self.period_s))
        try:
            self._pub.put(pack("heartbeat", self._body(self._seq)))
            self.sent += 1
        except Exception:
            self.drops.add("heartbeat:send_failed")  # a closing session; the thread is being stopped

    def start(self) -> "HeartbeatSender":
        self._loop.start()
        return self

    def stop(self) -> None:
        self._loop.stop()
        for ent in (self._sub, self._pub):
            try:
                ent.undeclare()
            except Exception:
                pass

    def __enter__(self) -> "HeartbeatSender":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
