"""What the operator's station puts on the bus: acknowledged commands and pose fixes (`Commander`)
and the wind (`WindSender`). Used by the `swarm` console commands and the hardware supervisor;
the heartbeat is swarmd.heartbeat.

An acknowledged command carries an `id`; every robot it reaches answers on
swarm/<s>/robots/<r>/ack (docs/protocol.md#ack). The commander publishes once on the swarm key (or
the robots' own keys), then re-sends the same message, with the same id, on the own key of each
robot that has not answered, every resend_s, until all have answered or timeout_s has passed.
Robots apply an id once and acknowledge it every time, so re-sending is safe.
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from dataclasses import dataclass, field
from typing import Callable

from swarmd import keys
from swarmd.bus import publisher
from swarmd.errors import ConfigError
from swarmd.messages import DropCounter, pack, receive_own
from swarmd.periodic import Periodic


#: the liveliness subscriber's history of existing tokens is given this long to arrive (s)
SETTLE_S = 0.3


def new_id(prefix: str) -> str:
    """A fresh command id (control and pose-fix ids: 1-64 of [A-Za-z0-9_.:-])."""
    return f"{prefix}-{uuid.uuid4().hex[:16]}"


@dataclass
class Outcome:
    """What became of one acknowledged command: every target robot's ack, or None."""

    id: str
    cmd: str
    targets: list[str]
    acks: dict[str, dict | None]
    latency_s: dict[str, float] = field(default_factory=dict)
    lost: set[str] = field(default_factory=set)  # targets whose liveliness token went during the wait

    @property
    def missing(self) -> list[str]:
        return sorted(r for r, a in self.acks.items() if a is None)

    @property
    def refused(self) -> list[str]:
        return sorted(r for r, a in self.acks.items() if a is not None and not a["ok"])

    @property
    def ok(self) -> bool:
        return bool(self.targets) and not self.missing and not self.refused

    def lines(self) -> list[str]:
        """One line per robot, for people."""
        out = []
        for r in self.targets:
            a = self.acks.get(r)
            if a is None:
                why = " (its liveliness token went)" if r in self.lost else ""
                out.append(f"{r}: {self.cmd} NOT ACKNOWLEDGED{why}")
            else:
                ms = 1000.0 * self.latency_s.get(r, 0.0)
                word = "ok" if a["ok"] else "REFUSED"
                out.append(f"{r}: {self.cmd} {word} ({ms:.0f} ms)" + (f": {a['detail']}" if a["detail"] else ""))
        return out


class Commander:
    """Sends control messages and pose fixes that robots acknowledge, and knows the live robots."""

    def __init__(self, session, swarm_id: str, source: str = "console"):
        self.session = session
        self.swarm = keys.check_id("--swarm", swarm_id)
        self.source = source
        self.drops = DropCounter()
        self._cond = threading.Condition()
        self._acks: dict[str, dict[str, tuple[dict, float]]] = {}  # id -> robot -> (ack, received)
        self._alive: set[str] = set()
        self._pubs: dict[str, object] = {}
        self._t0 = time.monotonic()
        self._subs = [
            session.declare_subscriber(keys.ack_all(swarm_id), self._on_ack),
            session.liveliness().declare_subscriber(keys.liveliness_all(swarm_id), self._on_token, history=True),
        ]

    # ------------------------------------------------------------ callbacks
    def _on_ack(self, sample) -> None:
        ack = receive_own("ack", sample, self.drops)
        if ack is None:
            return
        with self._cond:
            waiting = self._acks.get(ack["id"])
            if waiting is not None and ack["robot"] not in waiting:
                waiting[ack["robot"]] = (ack, time.monotonic())
                self._cond.notify_all()

    def _on_token(self, sample) -> None:
        key = str(sample.key_expr)
        robot = keys.robot_of(key)
        if robot is None or key != keys.liveliness(self.swarm, robot):
            return
        import zenoh

        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(robot)
            else:
                self._alive.discard(robot)
            self._cond.notify_all()

    # ------------------------------------------------------------ robots
    def robots(self, timeout_s: float = 2.0) -> list[str]:
        """The robots holding a liveliness token now: the tokens our liveliness subscriber has
        been told of (its history arrives a few ms after the session opens: we give it
        SETTLE_S) joined with the answer to a liveliness query."""
        import zenoh

        wait = self._t0 + SETTLE_S - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        found = set()
        try:
            replies = self.session.liveliness().get(keys.liveliness_all(self.swarm), timeout=timeout_s,
                                                    handler=zenoh.handlers.FifoChannel(4096))
            for reply in replies:
                if reply.ok is not None:
                    key = str(reply.ok.key_expr)
                    robot = keys.robot_of(key)
                    if robot is not None and key == keys.liveliness(self.swarm, robot):
                        found.add(robot)
        except Exception:
            pass
        with self._cond:
            return sorted(found | self._alive)

    def alive(self) -> set[str]:
        with self._cond:
            return set(self._alive)

    # ------------------------------------------------------------ sending
    def _pub(self, key: str):
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = publisher(self.session, key, high=True)
        return pub

    def _until_acked(self, cid: str, cmd: str, targets, first: Callable[[], None],
                     again: Callable[[str], None], timeout_s: float, resend_s: float,
                     grow: bool = False) -> Outcome:
        """Send, then re-send to the silent until all of `targets` (a list, or a callable asked
        after the first send) acknowledged or timeout_s passed."""
        t0 = time.monotonic()
        with self._cond:
            self._acks[cid] = {}
        try:
            first()
            targets = list(targets() if callable(targets) else targets)
            tokens_at_start = self.alive() | set(targets)
            deadline = t0 + timeout_s
            next_send = t0 + resend_s
            while True:
                with self._cond:
                    got = dict(self._acks[cid])
                    if grow:  # robots that appear while we wait get it too (an e-stop reaches everyone)
                        targets += sorted(self._alive - set(targets))
                    missing = [r for r in targets if r not in got]
                    now = time.monotonic()
                    if (not missing and targets) or now >= deadline:
                        break
                    if now < next_send:
                        self._cond.wait(min(next_send, deadline) - now)
                        continue
                for r in missing:
                    again(r)
                next_send = time.monotonic() + resend_s
        finally:
            with self._cond:
                got = self._acks.pop(cid)
                alive = set(self._alive)
        acks = {r: (got[r][0] if r in got else None) for r in targets}
        return Outcome(cid, cmd, targets, acks, {r: got[r][1] - t0 for r in targets if r in got},
                       {r for r in targets if r not in got and r in tokens_at_start and r not in alive})

    def control(self, cmd: str, robots: list[str] | None = None, params: dict | None = None,
                trial: str | None = None, timeout_s: float = 3.0, resend_s: float = 0.25,
                cid: str | None = None, after_first: Callable[[], None] | None = None) -> Outcome:
        """Send `cmd` to `robots` (default: every live robot, on the swarm key: sent at once,
        the live robots are listed afterwards) until each acknowledges or timeout_s passes.
        `cid`: the id to use (default: a fresh one); `after_first`: called once it went out."""
        cid = cid or new_id(cmd)
        body = {"cmd": cmd, "params": dict(params or {}), "id": cid}
        if trial:
            body["trial"] = trial
        pack("control", dict(body, t=0.0))  # a bad message fails here, before anything is sent
        everyone = robots is None
        targets = self.robots if everyone else list(robots)

        def payload():  # stamped when sent: `t` is the send time of this copy
            return pack("control", dict(body, t=time.time()))

        def first():
            if everyone:
                self._pub(keys.control(self.swarm)).put(payload())
            else:
                for r in targets:
                    self._pub(keys.robot_control(self.swarm, r)).put(payload())
            if after_first is not None:
                after_first()

        return self._until_acked(cid, cmd, targets, first,
                                 lambda r: self._pub(keys.robot_control(self.swarm, r)).put(payload()),
                                 timeout_s, resend_s, grow=everyone and cmd == "estop")

    def pose_fixes(self, poses: dict[str, tuple[float, float, float]], timeout_s: float = 3.0,
                   resend_s: float = 0.25) -> Outcome:
        """Send each robot its pose fix (one id for the batch) until each acknowledges."""
        cid = new_id("pose")
        bodies = {r: {"pose": [float(v) for v in p], "id": cid, "source": self.source} for r, p in poses.items()}
        for b in bodies.values():
            pack("pose_fix", dict(b, t=0.0))  # a bad pose fails here, before anything is sent

        def send(r):
            self._pub(keys.pose_fix(self.swarm, r)).put(pack("pose_fix", dict(bodies[r], t=time.time())))

        return self._until_acked(cid, "pose_fix", sorted(poses), lambda: [send(r) for r in sorted(poses)],
                                 send, timeout_s, resend_s)

    def close(self) -> None:
        for ent in [*self._subs, *self._pubs.values()]:
            try:
                ent.undeclare()
            except Exception:
                pass
        self._subs, self._pubs = [], {}


class FixedWindSource:
    """A fixed wind: speed (m/s, >= 0) towards direction (rad CCW from +x, where the air moves to)."""

    def __init__(self, speed_mps: float, direction_rad: float):
        if not (math.isfinite(speed_mps) and speed_mps >= 0):
            raise ConfigError("--speed", speed_mps, "must be a number >= 0 (m/s)")
        if not math.isfinite(direction_rad):
            raise ConfigError("--dir", direction_rad, "must be a finite angle (rad)")
        self.speed_mps, self.direction_rad = float(speed_mps), float(direction_rad)

    def __call__(self) -> tuple[list[float] | None, str | None]:
        return [self.speed_mps * math.cos(self.direction_rad), self.speed_mps * math.sin(self.direction_rad)], None


class WindSender:
    """Publishes `source()` on swarm/<s>/wind at rate_hz from a thread.

    `source()` returns ([u, v] m/s in the world frame, None) or (None, why): no reading (a stale or
    unplugged anemometer) publishes nothing, so the robots' own stale-wind rule stops them."""

    def __init__(self, session, swarm_id: str, source: Callable[[], tuple], rate_hz: float = 5.0,
                 name: str = "wind", on_gap: Callable[[str], None] | None = None):
        if not (math.isfinite(rate_hz) and 0.1 <= rate_hz <= 50):
            raise ConfigError("--rate", rate_hz, "must be in [0.1, 50] Hz")
        self.source = source
        self.period_s = 1.0 / rate_hz
        self.name = name
        self.on_gap = on_gap
        self.sent = 0
        self.gaps = 0
        self.last: list[float] | None = None
        self._gap: str | None = None
        self._pub = publisher(session, keys.wind(keys.check_id("--swarm", swarm_id)), drop=True)
        self._loop = Periodic(self.period_s, self.publish_once, "wind-sender")

    def publish_once(self) -> bool:
        try:
            wind, why = self.source()
        except Exception as exc:  # a source bug must not end the broadcast silently
            wind, why = None, f"{type(exc).__name__}: {exc}"
        if wind is None:
            self.gaps += 1
            if why != self._gap and self.on_gap is not None:
                self.on_gap(why or "no reading")
            self._gap = why
            return False
        if self._gap is not None and self.on_gap is not None:
            self.on_gap("")  # back
        self._gap = None
        try:
            self._pub.put(pack("wind", {"t": time.time(), "wind": [float(wind[0]), float(wind[1])],
                                        "source": self.name}))
        except Exception:
            return False
        self.last = [float(wind[0]), float(wind[1])]
        self.sent += 1
        return True

    def start(self) -> "WindSender":
        self._loop.start()
        return self

    def stop(self) -> None:
        self._loop.stop()
        try:
            self._pub.undeclare()
        except Exception:
            pass
