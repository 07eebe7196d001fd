"""The peer table: the latest state of every other robot, filled from Zenoh.

Membership comes from liveliness tokens (a robot's token disappears when its process or link
dies); freshness from the local receive time of its last state (peer_timeout_s). In lockstep the
agent also waits here, each tick, for the states its peers publish for that same tick.

Nothing a sender puts in a message can wedge the table:
* sequence numbers: a state is taken when its `seq` is above the last one by at most
  MAX_SEQ_JUMP, or below it (a restarted agent counts from 0 again), or when the last state is
  older than the timeout; a duplicate, and an absurd jump forward (say seq = 2**62), are refused
  and counted, so one forged message cannot make a robot's real states look old;
* bounds: at most MAX_PEERS robots are held (the stalest is evicted for a newcomer), and the
  sets of withdrawn and expired tokens are bounded alike; every refusal is counted by cause;
* members: when the run's members are known (lockstep: the trial's roster from the sim server),
  states and tokens of robots outside it change nothing: they are counted and dropped, and the
  barrier waits for exactly the members the world holds this tick.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from swarmd.control.brain import within_range

#: a state more than this far ahead of the last accepted `seq` is refused (at 10 Hz: 16 minutes)
MAX_SEQ_JUMP = 10_000
#: the most robots a peer table holds (and the most withdrawn or expired ids it remembers)
MAX_PEERS = 4096


@dataclass
class Peer:
    robot: str
    state: dict  # the validated state message (swarmd.messages field checkers)
    received: float  # time.monotonic() at receipt
    cell: tuple[int, int] | None = None  # the cell its state was published in (scoped keys)


class _BoundedSet:
    """A set that forgets its oldest entries beyond `limit`."""

    def __init__(self, limit: int):
        self.limit = limit
        self._d: OrderedDict[str, None] = OrderedDict()

    def add(self, x: str) -> None:
        self._d.pop(x, None)
        self._d[x] = None
        while len(self._d) > self.limit:
            self._d.popitem(last=False)

    def discard(self, x: str) -> None:
        self._d.pop(x, None)

    def __contains__(self, x) -> bool:
        return x in self._d

    def __iter__(self):
        return iter(list(self._d))

    def __len__(self) -> int:
        return len(self._d)


class PeerTable:
    def __init__(self, self_id: str, timeout_s: float, drops=None, max_peers: int = MAX_PEERS):
        self.self_id = self_id
        self.timeout_s = timeout_s
        self.drops = drops  # a swarmd.messages.DropCounter, or None
        self.max_peers = int(max_peers)
        self._peers: dict[str, Peer] = {}
        self._alive = _BoundedSet(self.max_peers)  # robots holding a liveliness token
        self._gone = _BoundedSet(self.max_peers)  # robots whose token was withdrawn (until they publish again)
        self._expired = _BoundedSet(self.max_peers)  # dropped by timeout while their token seemed present
        self._members: frozenset[str] | None = None  # the run's robots, when known
        self._cond = threading.Condition()

    def _drop(self, cause: str) -> None:
        if self.drops is not None:
            self.drops.add(cause)

    # ---- the run
    def set_members(self, robots) -> None:
        """The robots of this run (None: anyone); states and tokens of others are then ignored."""
        with self._cond:
            self._members = None if robots is None else frozenset(str(r) for r in robots)
            if self._members is not None:
                for r in [r for r in self._peers if r not in self._members]:
                    del self._peers[r]
            self._cond.notify_all()

    @property
    def members(self) -> frozenset[str] | None:
        return self._members

    def _is_member(self, robot: str) -> bool:
        return self._members is None or robot in self._members

    # ---- writers (Zenoh callback threads)
    def update(self, state: dict, now: float | None = None, cell: tuple[int, int] | None = None) -> bool:
        """Store a peer's state (and the cell it came from); returns True when the robot is new."""
        return self.offer(state, now, cell) == "new"

    def offer(self, state: dict, now: float | None = None, cell: tuple[int, int] | None = None) -> str:
        """Store a peer's state if the sequence rules take it: "new" (a robot not in the table),
        "updated", or "refused" (counted by cause)."""
        robot = state["robot"]
        if robot == self.self_id:
            return "refused"
        if not self._is_member(robot):
            self._drop("state:not_member")
            return "refused"
        now = time.monotonic() if now is None else now
        with self._cond:
            old = self._peers.get(robot)
            if old is not None:
                seq, last = state["seq"], old.state["seq"]
                fresh = now - old.received <= self.timeout_s
                if seq == last and fresh:
                    self._drop("state:duplicate")
                    return "refused"
                if seq > last + MAX_SEQ_JUMP and fresh:
                    self._drop("state:seq_jump")  # a forged or corrupt sequence number
                    return "refused"
                # seq < last: a restarted agent counts again from the start; accepted
            elif len(self._peers) >= self.max_peers:
                stalest = min(self._peers.values(), key=lambda p: p.received)
                del self._peers[stalest.robot]
                self._drop("state:table_full_evicted")
            self._peers[robot] = Peer(robot, state, now, cell)
            self._gone.discard(robot)
            self._cond.notify_all()
            return "new" if old is None else "updated"

    def token(self, robot: str, alive: bool) -> bool:
        """Liveliness change; returns True when it changed membership."""
        if robot == self.self_id:
            return False
        if not self._is_member(robot):
            self._drop("token:not_member")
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

    def alive_count(self) -> int:
        with self._cond:
            return len(self._alive)

    def states(self, tick: int | None = None) -> list[dict]:
        """States sorted by robot id (a fixed order keeps force sums deterministic)."""
        with self._cond:
            return [
                self._peers[r].state
                for r in sorted(self._peers)
                if tick is None or self._peers[r].state["tick"] == tick
            ]

    def wait_tick(self, tick: int, expected, timeout_s: float) -> int:
        """Lockstep barrier: block until every robot in `expected` (the run's members the world
        holds this tick, without this robot) has published tick `tick`, or its token was
        withdrawn (it died: it will not publish), or the timeout passes. Returns how many have.

        `expected` may also be a number (the peers to wait for, when the members are unknown):
        then any robots count, and those whose token was withdrawn are not discounted."""
        deadline = time.monotonic() + timeout_s
        if isinstance(expected, int):
            want_n = expected

            def count() -> tuple[int, bool]:
                have = sum(1 for p in self._peers.values() if p.state["tick"] == tick)
                return have, have >= want_n
        else:
            want = {r for r in expected if r != self.self_id}

            def count() -> tuple[int, bool]:
                have = {r for r in want if r in self._peers and self._peers[r].state["tick"] == tick}
                missing = want - have
                return len(have), all(r in self._gone for r in missing)

        return self._wait_until(count, deadline)

    def _wait_until(self, count, deadline: float) -> int:
        """Wait (on the table's condition) until count() says done or the deadline passes; returns
        count()'s number then. count() runs under the lock, at every change of the table."""
        with self._cond:
            while True:
                n, done = count()
                left = deadline - time.monotonic()
                if done or left <= 0:
                    return n
                self._cond.wait(left)

    def wait_cells(self, tick: int, expected: dict, timeout_s: float) -> int:
        """Lockstep barrier with scoped subscriptions: block until, for every cell of `expected`
        ({cell: states of this tick published there by peers, from the census}), that many peers'
        states of tick `tick` from that cell are here, or the timeout passes. Returns how many are."""
        deadline = time.monotonic() + timeout_s

        def count() -> tuple[int, bool]:
            have: dict = {}
            for p in self._peers.values():
                if p.state["tick"] == tick and p.cell in expected:
                    have[p.cell] = have.get(p.cell, 0) + 1
            return sum(have.values()), all(have.get(c, 0) >= n for c, n in expected.items())

        return self._wait_until(count, deadline)

    def neighbours(self, position, delta_d_m: float, tick: int | None = None) -> tuple[list[str], np.ndarray]:
        """Peers within Delta_d of `position` (ids and (K, 2) positions, sorted by id): the same
        test the brain applies (swarmd.control.brain.within_range)."""
        p0 = np.asarray(position, dtype=float)[:2]
        states = self.states(tick)
        if not states:
            return [], np.zeros((0, 2))
        pts = np.array([st["pose"][:2] for st in states], dtype=float)
        keep = within_range(p0 - pts, np.float64(delta_d_m))
        return [st["robot"] for st, k in zip(states, keep) if k], pts[keep]
