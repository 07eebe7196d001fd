"""The `sim` driver: a robot body that lives in the lockstep sim server, reached over Zenoh.

observe() blocks until the server publishes this robot's observation for the next tick; act()
answers that tick with a command. The server advances the world only when every live robot has
answered, so the robot's clock is the server's tick (lockstep = True).

What arrives is checked before it can wait in line: observations are kept by tick, at most
INBOX ticks ahead of the last one answered (a tick at or before it is a replay; far ahead is
implausible), the newest copy of a tick wins; so a flood of forged observations cannot fill the
inbox or make the robot wait out a timeout. The roster the server sends (the run's members, per
epoch) is kept and handed to the agent with every observation of that epoch.
"""

from __future__ import annotations

import threading
import time

from drivers.sim_protocol import decode_obs, encode_cmd
from swarmd import keys
from swarmd.bus import publisher
from swarmd.driver import STOP, Command, Driver, Observation
from swarmd.errors import BadMessage
from swarmd.messages import DropCounter

#: how many ticks ahead of the last answered one an observation may be
INBOX = 16


class SimDriver(Driver):
    lockstep = True

    def __init__(self, session, swarm_id: str, robot_id: str, drops: DropCounter | None = None):
        self.session = session
        self.swarm_id = swarm_id
        self.robot_id = robot_id
        self.drops = drops or DropCounter()
        self._cond = threading.Condition()
        self._inbox: dict[int, Observation] = {}
        self._last: int | None = None  # the tick last handed out (None: any tick is next)
        self._tick: int | None = None  # the tick observed and not yet answered
        self._roster: tuple[int, tuple[str, ...]] | None = None  # (epoch, members)
        self._delivery: tuple[int, int] | None = None  # (heard, near) to tell the server with the next command
        self._sub = None
        self._pub = None

    def open(self) -> None:
        self._pub = publisher(self.session, keys.sim_cmd(self.swarm_id, self.robot_id))
        self._sub = self.session.declare_subscriber(keys.sim_obs(self.swarm_id, self.robot_id), self._on_obs)

    def _on_obs(self, sample) -> None:
        try:
            obs = decode_obs(sample.payload.to_bytes())
        except BadMessage as exc:
            self.drops.add(f"sim_obs:{exc.cause}")
            return
        except Exception:
            self.drops.add("sim_obs:bad_payload")
            return
        with self._cond:
            last = self._last
            if last is not None and obs.tick <= last:
                self.drops.add("sim_obs:stale_tick")
                return
            if last is not None and obs.tick > last + INBOX:
                self.drops.add("sim_obs:implausible_tick")
                return
            if last is None and len(self._inbox) >= INBOX and obs.tick not in self._inbox:
                self.drops.add("sim_obs:queue_full")
                return
            if obs.tick in self._inbox:
                self.drops.add("sim_obs:replaced")
            self._inbox[obs.tick] = obs
            self._cond.notify_all()

    def observe(self, timeout: float) -> Observation:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not self._inbox:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no observation from the sim server within {timeout:.1f} s")
                self._cond.wait(left)
            tick = min(self._inbox)
            obs = self._inbox.pop(tick)
            if not obs.extra.get("prime"):  # a priming observation is answered, not counted as a tick
                self._last = tick
                for stale in [k for k in self._inbox if k <= tick]:
                    del self._inbox[stale]
            self._tick = obs.tick
            epoch = obs.extra.get("epoch", 0)
            if "members" in obs.extra:
                self._roster = (epoch, obs.extra["members"])
            elif self._roster is not None and self._roster[0] == epoch:
                obs.extra["members"] = self._roster[1]
        return obs

    def flush(self) -> None:
        """A new trial: the tick starts again from 0; forget what was waiting."""
        with self._cond:
            self._inbox.clear()
            self._last = None
            self._tick = None

    def _send(self, cmd: Command, prime: bool = False) -> None:
        with self._cond:
            tick, self._tick = self._tick, None
            delivery, self._delivery = self._delivery, None
        if tick is None or self._pub is None:
            return  # nothing to answer: the world is not moving this robot
        heard, near = delivery if delivery is not None else (None, None)
        try:
            self._pub.put(encode_cmd(self.robot_id, tick, cmd, prime=prime, heard=heard, near=near))
        except Exception:  # session closed during shutdown
            self.drops.add("sim_cmd:send_failed")

    def answer_prime(self) -> None:
        """Answer a priming observation: this robot's subscriptions are in place."""
        self._send(STOP, prime=True)

    def report_delivery(self, heard: int, near: int) -> None:
        """States received this tick and how many were neighbours: sent with the next command."""
        with self._cond:
            self._delivery = (heard, near)

    def act(self, cmd: Command) -> None:
        self._send(cmd)

    def stop(self) -> None:
        """Answer the pending tick with zero speeds; between ticks the sim robot is not moving."""
        try:
            self._send(STOP)
        except Exception:
            pass

    def close(self) -> None:
        self.stop()
        for ent in (self._sub, self._pub):
            try:
                if ent is not None:
                    ent.undeclare()
            except Exception:
                pass
        self._sub = self._pub = None
