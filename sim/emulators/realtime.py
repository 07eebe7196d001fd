"""Run a sim World in real time behind emulated devices (for `swarm sim --devices emulated`).

Hardware drivers are not lockstep: they read devices at their own pace. So the world is stepped
on a wall-clock schedule (dt seconds of sim time per dt / speed seconds of real time), each
robot's next command is what its Roomba emulator was last told, every EmulatedRobot is synced
after the step, and the wind at each robot is broadcast on swarm/<swarm>/wind, as the paper's
experiments broadcast it. Overruns (a step taking longer than its slot) are counted, not hidden.
"""

from __future__ import annotations

import time

import numpy as np

from swarmd import keys, messages
from swarmd.periodic import Periodic


class RealtimeLoop:
    def __init__(self, world, robots: dict, session=None, swarm_id: str = "", speed: float = 1.0,
                 wind_every: int = 1, on_step=None):
        self.world = world
        self.robots = dict(robots)  # robot id -> EmulatedRobot
        self.session = session
        self.swarm_id = swarm_id
        self.speed = speed
        self.wind_every = max(1, int(wind_every))
        self.on_step = on_step  # called as on_step(world) after each step (recording, metrics)
        self.steps = 0
        self._loop = Periodic(world.dt / speed, self.step_once, "realtime-world")

    @property
    def overruns(self) -> int:
        """Steps that took longer than their slot (the next one then followed at once)."""
        return self._loop.overruns

    def step_once(self) -> None:
        self.world.step({rid: em.command() for rid, em in self.robots.items()})
        for em in self.robots.values():
            em.sync()
        self.steps += 1
        if self.session is not None and self.steps % self.wind_every == 1 % self.wind_every:
            self.publish_wind()
        if self.on_step is not None:
            self.on_step(self.world)

    def publish_wind(self) -> None:
        ids = list(self.robots)
        if not ids:
            return
        poses = self.world.poses()
        # One broadcast for the swarm (as in the paper): the mean wind over the robots.
        w = np.mean(self.world.wind_at(np.array([poses[r][:2] for r in ids])), axis=0)
        self.session.put(keys.wind(self.swarm_id),
                         messages.pack("wind", {"t": time.time(), "wind": [float(w[0]), float(w[1])]}))

    def start(self) -> "RealtimeLoop":
        if self.session is not None:
            self.publish_wind()
        self._loop.start()
        return self

    def stop(self) -> None:
        self._loop.stop()
