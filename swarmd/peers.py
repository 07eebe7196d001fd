"""The peer table: the latest state of every other robot, filled from Zenoh.

Membership comes from liveliness tokens (a robot's token disappears when its process or link
dies); freshness from the local receive time of its last state (peer_timeout_s). In lockstep the
agent also waits here, each tick, for the states its peers publish for that same tick.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np


@dataclass
class Peer:
    robot: str
    state: dict  # the validated state message (swarmd.messages._state)
    received: float  # time.monotonic() at receipt


class PeerTable:
    def __init__(self, self_id: str, timeout_s: float):
        self.self_id = self_id
        self.timeout_s = timeout_s
        self._peers: dict[str, Peer] = {}
        self._alive: set[str] = set()  # robots holding a liveliness token
        self._gone: set[str] = set()  # robots whose token was withdrawn (until they publish again)
        self._expired: set[str] = set()  # dropped by timeout while their token seemed present
        self._cond = threading.Condition()

    # ---- writers (Zenoh callback threads)
    def update(self, state: dict, now: float | None = None) -> bool:
        """Store a peer's state; returns True when the robot is new to the table."""
        robot = state["robot"]
        if robot == self.self_id:
            return False
        with self._cond:
            old = self._peers.get(robot)
            if old is not None and state["seq"] <= old.state["seq"]:
                return False  # a duplicate or reordered copy (a restarted agent first loses its token)
            self._peers[robot] = Peer(robot, state, time.monotonic() if now is None else now)
            self._gone.discard(robot)
            self._cond.notify_all()
            return old is None

    def token(self, robot: str, alive: bool) -> bool:
        """Liveliness change; returns True when it changed membership."""
        if robot == self.self_id:
            return False
        with self._cond:
            if alive:
                changed = robot not in self._alive
                self._alive.add(robot)
                self._expired.discard(robot)
                self._gone.discard(robot)
            else:
                changed = robot in self._alive or robot in self._peers or robot in self._expired
                self._alive.discard(robot)
                self._expired.discard(robot)
                self._peers.pop(robot, None)
                self._gone.add(robot)
            self._cond.notify_all()
            return changed

    def clear(self) -> None:
        with self._cond:
            self._peers.clear()
            self._cond.notify_all()

    # ---- readers (the control loop)
    def expire(self, now: float | None = None) -> list[str]:
        """Drop peers not heard from within timeout_s; returns the robots dropped."""
        now = time.monotonic() if now is None else now
        with self._cond:
            old = [r for r, p in self._peers.items() if now - p.received > self.timeout_s]
            for r in old:
                del self._peers[r]
                # Forget its token too: Zenoh may never deliver the DELETE of a peer cut off
                # together with others, and the token PUT on its return must count as a join.
                # Remember it, so that a DELETE that does come still counts as the token's loss.
                if r in self._alive:
                    self._alive.discard(r)
                    self._expired.add(r)
            return old

    def robots(self) -> list[str]:
        with self._cond:
            return sorted(self._peers)

    def alive(self) -> list[str]:
        with self._cond:
            return sorted(self._alive)

    def states(self, tick: int | None = None) -> list[dict]:
        """States sorted by robot id (a fixed order keeps force sums deterministic)."""
        with self._cond:
            return [
                self._peers[r].state
                for r in sorted(self._peers)
                if tick is None or self._peers[r].state["tick"] == tick
            ]

    def wait_tick(self, tick: int, n_peers: int, timeout_s: float) -> int:
        """Lockstep barrier: block until `n_peers` peers have published tick `tick`, or every
        robot whose token was withdrawn is discounted, or the timeout passes. Returns how many have."""
        deadline = time.monotonic() + timeout_s

        def count() -> tuple[int, bool]:
            have = {r for r, p in self._peers.items() if p.state["tick"] == tick}
            done = len(have) + len(self._gone - have) >= n_peers
            return len(have), done

        with self._cond:
            while True:
                n, done = count()
                left = deadline - time.monotonic()
                if done or left <= 0:
                    return n
                self._cond.wait(left)

    def neighbours(self, position, delta_d_m: float, tick: int | None = None) -> tuple[list[str], np.ndarray]:
        """Peers within Delta_d of `position` (ids and (K, 2) positions, sorted by id)."""
        ids, pts = [], []
        p0 = np.asarray(position, dtype=float)[:2]
        for st in self.states(tick):
            xy = np.asarray(st["pose"][:2])
            if float(np.hypot(*(xy - p0))) <= delta_d_m:
                ids.append(st["robot"])
                pts.append(xy)
        return ids, (np.array(pts) if pts else np.zeros((0, 2)))
