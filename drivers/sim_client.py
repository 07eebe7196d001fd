"""The `sim` driver: a robot body that lives in the lockstep sim server, reached over Zenoh.

observe() blocks until the server publishes this robot's observation for the next tick; act()
answers that tick with a command. The server advances the world only when every live robot has
answered, so the robot's clock is the server's tick (lockstep = True).
"""

from __future__ import annotations

import queue
import threading

from swarmd.driver import STOP, Command, Driver, Observation
from drivers.sim_protocol import decode_obs, encode_cmd
from swarmd import keys
from swarmd.bus import publisher
from swarmd.messages import BadMessage, DropCounter


class SimDriver(Driver):
    lockstep = True

    def __init__(self, session, swarm_id: str, robot_id: str, drops: DropCounter | None = None):
        self.session = session
        self.swarm_id = swarm_id
        self.robot_id = robot_id
        self.drops = drops or DropCounter()
        self._inbox: queue.Queue[Observation] = queue.Queue(maxsize=64)
        self._lock = threading.Lock()
        self._tick: int | None = None  # the tick last observed and not yet answered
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
        try:
            self._inbox.put_nowait(obs)
        except queue.Full:
            self.drops.add("sim_obs:queue_full")

    def observe(self, timeout: float) -> Observation:
        try:
            obs = self._inbox.get(timeout=timeout)
        except queue.Empty:
            raise TimeoutError(f"no observation from the sim server within {timeout:.1f} s") from None
        with self._lock:
            self._tick = obs.tick
        return obs

    def _send(self, cmd: Command) -> None:
        with self._lock:
            tick, self._tick = self._tick, None
        if tick is None or self._pub is None:
            return  # nothing to answer: the world is not moving this robot
        try:
            self._pub.put(encode_cmd(self.robot_id, tick, cmd))
        except Exception:  # session closed during shutdown
            self.drops.add("sim_cmd:send_failed")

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
