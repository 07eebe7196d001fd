"""The lockstep sim server: owns the World and the clock, serves robots over Zenoh.

One tick:  publish every live robot's observation (sim/<s>/robots/<r>/obs) -> wait until every
live robot has published its state for the tick (the server watches the swarm's states like any
observer) -> publish the census of the tick (sim/<s>/census: how many states each cell holds) ->
wait until every live robot has answered with its command (sim/<s>/robots/<r>/cmd) -> World.step.
The census lets a robot whose subscriptions are scoped by cell (swarmd/scope.py) know how many
states of the tick will reach it, so that the lockstep barrier stays exact without anyone being
told who its neighbours are. A trial begins with a priming round (`prime`): each robot gets its
first observation flagged, subscribes around where it stands, and answers; then tick 0 runs.
The server never tells a robot who its neighbours are: robots exchange states among themselves on
the swarm keys, exactly as on hardware. It does tell each robot who is in the run (the roster of
the world, in the first observation after it changes), so that the robots' lockstep barrier
waits for exactly those robots. A robot whose liveliness token disappears is removed from the
world at the next tick boundary and recorded in `lost`; the others go on.

The server's Zenoh session is normally the router the agents connect to (mode "router",
listening on an explicit loopback endpoint), so one process is the whole infrastructure.

It trusts nobody: commands, events and status are taken only from the run's members, only on
the key of the message's own robot, commands only for the tick being awaited; events are
bounded per robot and per trial; every refusal is counted by cause in `drops`.
"""

from __future__ import annotations

import logging
import threading
import time

import zenoh

from drivers.sim_protocol import decode_cmd_extra, encode_obs
from sim.world import World
from swarmd import keys
from swarmd.bus import publisher
from swarmd.driver import STOP, Command
from swarmd.errors import BadMessage
from swarmd.messages import DropCounter, pack, receive_own
from swarmd.peers import PeerTable

log = logging.getLogger("sim.server")

#: events kept per robot and kind per trial (beyond: counted as event:flood and dropped). Per kind,
#: so that a flood of one kind on a robot's key (say forged detections) cannot crowd out the
#: robot's own reset acknowledgement; a forger holding the robot's key (no ACL, as on the sim's
#: loopback bus) can still crowd out events of the kind it floods: `swarm acl` is the cure.
MAX_EVENTS_PER_ROBOT = 500
#: how long a tick waits for a live robot's command before going on without it (s)
CMD_TIMEOUT_S = 30.0


class SimServer:
    def __init__(self, session, swarm_id: str, cmd_timeout_s: float = CMD_TIMEOUT_S):
        self.session = session
        self.swarm = swarm_id
        self.cmd_timeout_s = cmd_timeout_s
        self.drops = DropCounter()
        self.world: World | None = None
        self._cond = threading.Condition()
        self._cmds: dict[str, Command] = {}
        self._waiting_tick: int | None = None
        self._priming = False
        self._alive: set[str] = set()
        self._dead: set[str] = set()
        #: the robots that may speak in this run (None before the first trial: anyone may announce a token)
        self.members: frozenset[str] | None = None
        self._epoch = 0  # changes whenever the world's roster does
        self._sent_epoch: dict[str, int] = {}
        self.lost: list[dict] = []  # {"robot", "t_s", "tick"} of robots that died during a run
        self.late_ticks = 0  # ticks that went on without some robot's command (timeout)
        self.events: list[dict] = []  # every member's event received (validated), in arrival order
        self._event_counts: dict[tuple[str, str], int] = {}
        #: (kind, detail) -> the robots that sent it: what wait_events asks, without scanning every event
        self._event_senders: dict[tuple[str, str], set[str]] = {}
        self.status: dict[str, dict] = {}  # latest status message per member
        self._pubs: dict[str, object] = {}
        self._states: dict[str, tuple | None] = {}  # this tick: robot -> cell of its state (None: no cell)
        self._seen = PeerTable("sim-server", timeout_s=5.0, drops=self.drops)  # the states' sequence rules
        self._primed: set[str] = set()
        #: sums over the ticks of this trial of what the robots reported with their commands
        self.delivery = {"heard": 0, "near": 0, "reports": 0}
        #: when a list: every report as (tick, robot, heard, near) (tests compare it with the world)
        self.delivery_log: list | None = None
        self._subs = [
            session.declare_subscriber(keys.sim_cmd_all(swarm_id), self._on_cmd),
            session.declare_subscriber(keys.state_all(swarm_id), self._on_state),
            session.declare_subscriber(keys.event_all(swarm_id), self._on_event),
            session.declare_subscriber(keys.status_all(swarm_id), self._on_status),
            session.liveliness().declare_subscriber(keys.liveliness_all(swarm_id), self._on_token, history=True),
        ]
        self._control_pub = publisher(session, keys.control(swarm_id))
        self._census_pub = publisher(session, keys.sim_census(swarm_id))

    # ------------------------------------------------------------------ callbacks
    def _member(self, robot: str | None, kind: str) -> bool:
        if robot is None or (self.members is not None and robot not in self.members):
            self.drops.add(f"{kind}:not_member")
            return False
        return True

    def _on_state(self, sample) -> None:
        st = receive_own("state", sample, self.drops)
        if st is None:
            return
        key = str(sample.key_expr)
        if not self._member(st["robot"], "state"):
            return
        # the robots' own sequence rules (a forged jump is refused here as by every peer)
        if self._seen.offer(st, cell=keys.cell_of_key(key)) == "refused":
            return
        with self._cond:
            if st["tick"] != self._waiting_tick or st["robot"] in self._states:
                return  # not this tick's, or a second state of it: the first counts
            self._states[st["robot"]] = keys.cell_of_key(key)
            self._cond.notify_all()

    def _on_cmd(self, sample) -> None:
        try:
            robot, tick, cmd, extra = decode_cmd_extra(sample.payload.to_bytes())
        except BadMessage as exc:
            self.drops.add(f"sim_cmd:{exc.cause}")
            return
        except Exception:
            self.drops.add("sim_cmd:bad_payload")
            return
        if keys.robot_of(str(sample.key_expr)) != robot:
            self.drops.add("sim_cmd:key_mismatch")
            return
        if not self._member(robot, "sim_cmd"):
            return
        with self._cond:
            if extra.get("prime"):
                if self._priming:
                    self._primed.add(robot)
                    self._cond.notify_all()
                return
            if tick != self._waiting_tick:
                self.drops.add("sim_cmd:stale_tick")
                return
            if robot not in self._cmds and "heard" in extra:
                self.delivery["heard"] += extra["heard"]
                self.delivery["near"] += extra.get("near", 0)
                self.delivery["reports"] += 1
                if self.delivery_log is not None and len(self.delivery_log) < 1_000_000:
                    self.delivery_log.append((tick, robot, extra["heard"], extra.get("near", 0)))
            self._cmds[robot] = cmd
            self._cond.notify_all()

    def _on_event(self, sample) -> None:
        ev = receive_own("event", sample, self.drops)
        if ev is None:
            return
        if not self._member(ev["robot"], "event"):
            return
        with self._cond:
            key = (ev["robot"], ev["kind"])
            n = self._event_counts.get(key, 0)
            if n >= MAX_EVENTS_PER_ROBOT:
                self.drops.add("event:flood")
                return
            self._event_counts[key] = n + 1
            self.events.append(ev)
            self._event_senders.setdefault((ev["kind"], ev["detail"]), set()).add(ev["robot"])
            self._cond.notify_all()

    def _on_status(self, sample) -> None:
        st = receive_own("status", sample, self.drops)
        if st is None:
            return
        if self._member(st["robot"], "status"):
            self.status[st["robot"]] = st

    def _on_token(self, sample) -> None:
        robot = keys.robot_of(str(sample.key_expr))
        if robot is None or str(sample.key_expr) != keys.liveliness(self.swarm, robot):
            return
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(robot)
                self._dead.discard(robot)
            else:
                self._alive.discard(robot)
                if self.members is None or robot in self.members:
                    self._dead.add(robot)
            self._cond.notify_all()

    # ------------------------------------------------------------------ waiting helpers
    def alive(self) -> set[str]:
        with self._cond:
            return set(self._alive)

    def wait_for_robots(self, robots, timeout_s: float, is_running=None) -> set[str]:
        """Block until every robot in `robots` holds a liveliness token; returns the missing ones."""
        want = set(robots)
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not want <= self._alive:
                left = deadline - time.monotonic()
                if left <= 0 or (is_running is not None and not is_running()):
                    break
                self._cond.wait(min(left, 0.2))
            return want - self._alive

    def control(self, cmd: str, params: dict | None = None, trial: str = "") -> None:
        """Publish a control message to every agent (swarm/<s>/control)."""
        body = {"cmd": cmd, "t": time.time(), "params": params or {}}
        if trial:
            body["trial"] = trial
        self._control_pub.put(pack("control", body))

    def wait_events(self, kind: str, detail: str, robots, timeout_s: float) -> set[str]:
        """Block until every robot in `robots` published event `kind` with `detail`; returns the missing."""
        want = set(robots)
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                seen = self._event_senders.get((kind, detail), set())
                missing = want - seen - self._dead
                left = deadline - time.monotonic()
                if not missing or left <= 0:
                    return missing
                self._cond.wait(min(left, 0.2))

    def events_of(self, kind: str, prefix: str = "") -> list[dict]:
        """The members' events of one kind whose detail starts with `prefix`."""
        with self._cond:
            return [e for e in self.events if e["kind"] == kind and e["detail"].startswith(prefix)]

    # ------------------------------------------------------------------ the clock
    def set_world(self, world: World) -> None:
        """A new trial: its world, and its robots as the run's members."""
        with self._cond:
            self.world = world
            self.members = frozenset(world.robot_ids)
            self._dead = {r for r in self._dead if r in self.members}
            self._epoch += 1
            self.events.clear()
            self._event_counts.clear()
            self._event_senders.clear()
            self._seen.clear()
            self.lost.clear()
            self.delivery = {"heard": 0, "near": 0, "reports": 0}
            self.status = {r: s for r, s in self.status.items() if r in self.members}

    def _obs_pub(self, robot: str):
        pub = self._pubs.get(robot)
        if pub is None:
            pub = self._pubs[robot] = publisher(self.session, keys.sim_obs(self.swarm, robot))
        return pub

    def _reap(self) -> None:
        """Remove robots whose agents died (token gone) from the world."""
        w = self.world
        with self._cond:
            dead = [r for r in w.robot_ids if r in self._dead]
        for r in dead:
            w.remove_robot(r)
            self.lost.append({"robot": r, "t_s": w.t, "tick": w.tick})
            log.warning("robot %s lost at t=%.1f s (liveliness token gone); removed from the world", r, w.t)
        if dead:
            self._epoch += 1

    def _publish_observations(self, robots, observations: dict | None, prime: bool = False) -> None:
        roster = list(robots)
        for r, obs in self.world.observe_all().items():
            if observations is not None:
                observations[r] = obs
            members = None
            if self._sent_epoch.get(r) != self._epoch:
                members = roster
                self._sent_epoch[r] = self._epoch
            self._obs_pub(r).put(encode_obs(obs, members=members, epoch=self._epoch, prime=prime))

    def prime(self, timeout_s: float | None = None) -> set[str]:
        """A trial's priming round: every robot gets its first observation flagged "prime" (it
        subscribes around where it stands and answers); returns the robots that did not answer."""
        w = self.world
        self._reap()
        robots = w.robot_ids
        with self._cond:
            self._primed = set()
            self._priming = True
        self._publish_observations(robots, None, prime=True)
        deadline = time.monotonic() + (self.cmd_timeout_s if timeout_s is None else timeout_s)
        with self._cond:
            while True:
                missing = {r for r in robots if r not in self._primed and r not in self._dead}
                left = deadline - time.monotonic()
                if not missing or left <= 0:
                    break
                self._cond.wait(min(left, 0.5))
            self._priming = False
        return missing

    def tick(self, observations: dict | None = None) -> dict[str, Command]:
        """Run one lockstep tick; returns the commands applied. `observations`, if given, is filled
        with the observation each robot was sent (for logging)."""
        w = self.world
        self._reap()
        robots = w.robot_ids
        with self._cond:
            self._cmds = {}
            self._states = {}
            self._waiting_tick = w.tick
        self._publish_observations(robots, observations)
        deadline = time.monotonic() + self.cmd_timeout_s
        with self._cond:
            # every live robot's state of this tick, then the census
            while True:
                pending = [r for r in robots if r not in self._states and r not in self._dead]
                left = deadline - time.monotonic()
                if not pending or left <= 0:
                    break
                self._cond.wait(min(left, 0.5))
            census: dict = {}
            for cell in self._states.values():
                if cell is not None:
                    census[cell] = census.get(cell, 0) + 1
        self._census_pub.put(pack("census", {"tick": w.tick, "cells": [[c[0], c[1], n] for c, n in census.items()]}))
        with self._cond:
            while True:
                pending = [r for r in robots if r not in self._cmds and r not in self._dead]
                left = deadline - time.monotonic()
                if not pending or left <= 0:
                    break
                self._cond.wait(min(left, 0.5))
            if pending:
                self.late_ticks += 1
                log.warning("tick %d: no command from %s within %.1f s; they stand still",
                            w.tick, ",".join(pending), self.cmd_timeout_s)
            cmds = {r: self._cmds.get(r, STOP) for r in robots if r in w.robot_ids}
            self._waiting_tick = None
        w.step(cmds)
        return cmds

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        self._subs = []
