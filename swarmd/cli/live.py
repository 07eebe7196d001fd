"""The console's live picture of one swarm, built from what the robots publish on Zenoh.

`SwarmView` subscribes to the swarm's liveliness tokens, states, statuses, events, broadcast wind
and acknowledgements, validates every message with `swarmd.messages` (a malformed one is counted
under its cause in `drops` and skipped), and keeps per robot the latest of each with the time it
was heard. `swarm ls`, `swarm watch` and `swarm record` all read it; `listeners` get every valid
message as it arrives (the recorder writes them to MCAP).

Status messages of protocol v2 carry `faults`, `battery`, `drivers`, `pose_source`,
`last_heartbeat_age_s` and `moving_allowed`; older agents send none of them. Shown fields are
taken from the status when it has them; faults otherwise come from the fault / fault_cleared
events seen since the view started.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

from swarmd import keys
from swarmd.messages import VALIDATORS, DropCounter, receive_own, receive_sample

#: Robot ids a view keeps at most (forged ids beyond it are refused and counted).
MAX_ROBOTS = 4096
#: Events kept for the log.
MAX_EVENTS = 500
#: Status fields of protocol v2, shown when a status carries them.
V2_STATUS_FIELDS = ("faults", "battery", "drivers", "pose_source", "last_heartbeat_age_s", "moving_allowed")


@dataclass
class RobotView:
    robot: str
    alive: bool = False
    state: dict | None = None
    status: dict | None = None
    heard: float | None = None  # monotonic time of the last message of any kind
    joined: float | None = None  # monotonic time its token appeared
    left: float | None = None  # monotonic time its token went away
    event_faults: set[str] = field(default_factory=set)
    last_ack: dict | None = None

    def faults(self) -> list[str]:
        st = self.status or {}
        if isinstance(st.get("faults"), list):
            return [str(f) for f in st["faults"]]
        return sorted(self.event_faults)

    def mode(self) -> str:
        """estop | running | stopped | lost | unknown (no status heard yet)."""
        if not self.alive:
            return "lost"
        st = self.status
        if st is None:
            return "unknown"
        if st.get("estop"):
            return "estop"
        return "running" if st.get("running") else "stopped"

    def row(self, now: float) -> dict:
        """The JSON form shown by `swarm ls --json` and served at /api/robots."""
        s, st = self.state or {}, self.status or {}
        drops = st.get("drops") or {}
        out = {
            "robot": self.robot,
            "alive": self.alive,
            "mode": self.mode(),
            "pose": s.get("pose"),
            "wind": s.get("wind"),
            "gas": s.get("gas"),
            "detection": s.get("detection"),
            "t": s.get("t"),
            "seq": s.get("seq"),
            "running": st.get("running"),
            "estop": st.get("estop"),
            "faults": self.faults(),
            "battery": st.get("battery"),
            "dropped_messages": sum(drops.values()) if st else None,
            "drops": drops,
            "overruns": st.get("overruns"),
            "last_heard_s": None if self.heard is None else round(now - self.heard, 3),
        }
        for k in V2_STATUS_FIELDS:
            if k not in out and k in st:
                out[k] = st[k]
        return out


Listener = Callable[[str, str, dict], None]  # (kind, robot or "", message)


class SwarmView:
    """Live table of one swarm's robots. Use as a context manager or call close()."""

    def __init__(self, session, swarm: str, *, listeners: list[Listener] | None = None,
                 max_robots: int = MAX_ROBOTS, events_kept: int = MAX_EVENTS):
        import zenoh

        self.session = session
        self.swarm = swarm
        self.drops = DropCounter()
        self.listeners = list(listeners or [])
        self.max_robots = max_robots
        self._lock = threading.RLock()  # predicates of wait() read the view under the same lock
        self._changed = threading.Condition(self._lock)
        self.robots: dict[str, RobotView] = {}
        self.events: collections.deque[dict] = collections.deque(maxlen=events_kept)
        self.wind: dict | None = None  # the last broadcast wind (swarm/<s>/wind)
        self.started = time.monotonic()
        self.started_wall = time.time()
        self._zenoh_put = zenoh.SampleKind.PUT  # before the subscribers: history arrives at once
        s = swarm
        self._subs = [
            session.declare_subscriber(keys.state_all(s), self._on_state),
            session.declare_subscriber(keys.status_all(s), self._on_status),
            session.declare_subscriber(keys.event_all(s), self._on_event),
            session.declare_subscriber(keys.wind(s), self._on_wind),
            session.declare_subscriber(keys.ack(s, "*"), self._on_ack),
            # a callback handler: the default one hangs beyond ~256 tokens with history=True
            session.liveliness().declare_subscriber(keys.liveliness_all(s), self._on_token, history=True),
        ]

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "SwarmView":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        self._subs = []

    # ------------------------------------------------------------------ bookkeeping
    def _robot(self, robot: str, cause: str) -> RobotView | None:
        """The robot's entry (made on first sight); None when the table is full (counted)."""
        rv = self.robots.get(robot)
        if rv is None:
            if len(self.robots) >= self.max_robots and not self._evict():
                self.drops.add(f"{cause}:table_full")
                return None
            rv = self.robots[robot] = RobotView(robot)
        return rv

    def _evict(self) -> bool:
        """Forget the robot without a token that was heard least recently; False if every robot is live."""
        gone = [r for r in self.robots.values() if not r.alive]
        if not gone:
            return False
        oldest = min(gone, key=lambda r: r.heard or -math.inf)
        del self.robots[oldest.robot]
        return True

    def _keyed(self, kind: str, sample) -> tuple[str, dict] | None:
        msg = receive_own(kind, sample, self.drops)
        return None if msg is None else (msg["robot"], msg)

    def _notify(self, kind: str, robot: str, msg: dict) -> None:
        for fn in self.listeners:
            try:
                fn(kind, robot, msg)
            except Exception:  # a listener's bug must not stop the view
                self.drops.add(f"listener:{kind}")

    # ------------------------------------------------------------------ callbacks (Zenoh threads)
    def _on_state(self, sample) -> None:
        got = self._keyed("state", sample)
        if got is None:
            return
        robot, st = got
        with self._changed:
            rv = self._robot(robot, "state")
            if rv is None:
                return
            rv.state, rv.heard = st, time.monotonic()
            self._changed.notify_all()
        self._notify("state", robot, st)

    def _on_status(self, sample) -> None:
        got = self._keyed("status", sample)
        if got is None:
            return
        robot, st = got
        with self._changed:
            rv = self._robot(robot, "status")
            if rv is None:
                return
            rv.status, rv.heard = st, time.monotonic()
            self._changed.notify_all()
        self._notify("status", robot, st)

    def _on_event(self, sample) -> None:
        got = self._keyed("event", sample)
        if got is None:
            return
        robot, ev = got
        with self._changed:
            rv = self._robot(robot, "event")
            if rv is None:
                return
            rv.heard = time.monotonic()
            if ev["kind"] == "fault":
                rv.event_faults.add(ev["detail"][:120])
            elif ev["kind"] == "fault_cleared":
                rv.event_faults.discard(ev["detail"])
            self.events.append({**ev, "wall": time.time()})
            self._changed.notify_all()
        self._notify("event", robot, ev)

    def _on_wind(self, sample) -> None:
        w = receive_sample("wind", sample, self.drops)
        if w is None:
            return
        with self._changed:
            self.wind = w
        self._notify("wind", "", w)

    def _on_ack(self, sample) -> None:
        """Acknowledgements (protocol v2): kept as the robot's last ack and shown in the event log."""
        if "ack" not in VALIDATORS:  # an older swarmd.messages: acks are not part of the protocol yet
            return
        got = self._keyed("ack", sample)
        if got is None:
            return
        robot, ack = got
        with self._changed:
            rv = self._robot(robot, "ack")
            if rv is None:
                return
            rv.last_ack, rv.heard = ack, time.monotonic()
            self.events.append({"robot": robot, "t": ack.get("t", 0.0), "kind": "ack",
                                "detail": f"{ack.get('cmd')} {ack.get('id')} {'ok' if ack.get('ok') else 'refused'}"
                                          + (f": {ack['detail']}" if ack.get("detail") else ""),
                                "wall": time.time()})
            self._changed.notify_all()
        self._notify("ack", robot, ack)

    def _on_token(self, sample) -> None:
        key = str(sample.key_expr)
        robot = keys.robot_of(key)
        if robot is None or key != keys.liveliness(self.swarm, robot) or not keys.ID_PATTERN.match(robot):
            self.drops.add("token:bad_key")
            return
        alive = sample.kind == self._zenoh_put
        with self._changed:
            rv = self._robot(robot, "token")
            if rv is None:
                return
            now = time.monotonic()
            rv.alive = alive
            if alive:
                rv.joined, rv.left = now, None
            else:
                rv.left = now
            self._changed.notify_all()
        self._notify("token", robot, {"alive": alive})

    # ------------------------------------------------------------------ reading
    def wait(self, predicate: Callable[["SwarmView"], bool], timeout_s: float) -> bool:
        """Block until predicate(view) holds (checked on every change) or the timeout passes."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while not predicate(self):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(min(left, 0.2))
            return True

    def live(self) -> list[str]:
        with self._lock:
            return sorted(r.robot for r in self.robots.values() if r.alive)

    def rows(self, robots: list[str] | None = None, include_lost: bool = False) -> list[dict]:
        now = time.monotonic()
        with self._lock:
            chosen = [self.robots[r] for r in sorted(self.robots) if robots is None or r in robots]
            return [rv.row(now) for rv in chosen if rv.alive or include_lost or robots is not None]

    def snapshot(self, robots: list[str] | None = None, include_lost: bool = False) -> dict:
        """Everything `swarm ls --json` prints."""
        rows = self.rows(robots, include_lost)
        return {
            "swarm": self.swarm,
            "time": time.time(),
            "robots": rows,
            "wind": self.wind["wind"] if self.wind else None,
            "console_drops": self.drops.snapshot(),
        }
