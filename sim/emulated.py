"""The emulated-devices swarm: real agents on the real hardware drivers, against a simulated world
behind pseudo-terminal Roomba, URG-04LX and gas-bridge emulators (sim/emulators/).

    with EmulatedSwarm(n_robots=3, world={"wind": {"speed_mps": 1}}, seed=1) as swarm:
        outcome = swarm.run_trial(TrialSetup(seconds=25))

One world steps on the wall clock (sim/emulators/realtime.py); each agent's hardware driver
reads its devices at its own pace, so runs are real time and not reproducible bit for bit. It
runs one fixed-duration run per swarm (`swarm sim --devices emulated --seconds S`).
"""

from __future__ import annotations

import os
import time

import numpy as np

from sim.processes import SimSwarm
from sim.trial import TrialRecorder, TrialSetup, nominal_d1, release_region, wind_direction
from sim.world import World
from swarmd.errors import ConfigError, SwarmdError


class EmulatedSwarm(SimSwarm):
    engine = "processes"
    devices = "emulated"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.emulated: dict = {}  # robot id -> sim.emulators.EmulatedRobot
        self._emu_world: World | None = None

    def _before_agents(self) -> None:
        """One world in real time behind pty devices; each agent gets a hardware [driver] table."""
        from sim.emulators import EmulatedRobot

        cfg = self.world_config()
        world = World(cfg, self.seed)
        world.random_release(self.robot_ids, release_region(cfg, self.n_robots), 0.3)
        self._emu_world = world
        self.emulated = {rid: EmulatedRobot(world, rid) for rid in self.robot_ids}

    def _after_agents(self) -> None:
        for em in self.emulated.values():
            em.close()
        self.emulated = {}

    def agent_config(self, rid: str) -> dict:
        from sim.emulators import driver_config

        cfg = super().agent_config(rid)
        cfg["driver"] = driver_config(self.emulated[rid])
        rc = self._emu_world.cfg.robot
        cfg["control"] = {"robot_radius_m": rc.radius_m, "v_max_mps": rc.v_max_mps,
                          "omega_max_rps": rc.omega_max_rps, **cfg["control"]}
        return cfg

    def run_trial(self, setup: TrialSetup, progress=None) -> dict:
        """Real time: the world steps on the wall clock behind the emulated devices; the agents'
        hardware drivers read them at their own pace. Needs a fixed duration (setup.seconds)."""
        from sim.emulators.realtime import RealtimeLoop

        setup.check()
        if setup.seconds is None or self._trials:
            raise ConfigError("--devices", "emulated", "runs one fixed-duration run (give --seconds)")
        if setup.formation != "line" or setup.d1_m is not None or setup.upwind:
            self.server.control("params", {"formation": setup.formation, "d1_m": setup.d1_m,
                                           "upwind": bool(setup.upwind)})
        wall0 = time.monotonic()
        self._trials += 1
        world = self._emu_world
        cfg = world.cfg
        ids = list(world.robot_ids)
        rec = TrialRecorder(setup, ids, nominal_d1(setup, cfg, self.law), wind_direction(cfg), world.dt)
        self.server.set_world(world)
        ems = self.emulated

        def on_step(w):
            poses = w.poses()
            cmd = np.array([(c.v, c.omega) for c in (ems[r].command() for r in ids)], dtype=float).reshape(-1, 2)
            rec.record(w.tick - 1, w.t, np.array([poses[r] for r in ids]), w.gas.reading.copy(),
                       w.gas.detected.copy(), cmd)
            if progress is not None:
                progress(w)

        from swarmd.heartbeat import HeartbeatSender  # the hardware drivers' agents need a heartbeat to move

        heartbeat = HeartbeatSender(self.session, self.swarm_id, source=f"sim-{os.getpid()}").start()
        loop = RealtimeLoop(world, ems, self.session, self.swarm_id, on_step=on_step).start()
        try:
            while not rec.finished(world.t) and not self._closing.is_set():
                if not self.agents.running() and not self._closing.is_set():
                    raise SwarmdError("every agent process exited; see the logs in " + str(self.workdir / "agents"))
                time.sleep(0.05)
        finally:
            loop.stop()
            heartbeat.stop()
        return self._outcome(rec, world, cfg, None, wall0, f"{self.swarm_id}-1", late_ticks=loop.overruns)
