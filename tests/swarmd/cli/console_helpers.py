"""Helpers of the console tests: a live simulated swarm (real swarmd agent processes around the
lockstep sim server, which is also the Zenoh router on a free loopback port), ticking in a
background thread at a watchable pace, and the `swarm` CLI run as a real subprocess."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]


class StopRun(Exception):
    """Raised from the tick callback to end the background trial."""


class LiveSim:
    """SimSwarm(n) running one long trial in a thread, paced to `tick_hz` ticks per wall second
    (never faster; slower when the machine is busy)."""

    def __init__(self, n: int = 3, tick_hz: float = 25.0, swarm_id: str | None = None, seed: int = 1,
                 upwind: bool = False):
        from sim.processes import SimSwarm

        self.swarm = SimSwarm(n, {"wind": {"speed_mps": 1.0}}, seed=seed, swarm_id=swarm_id)
        self.tick_hz = tick_hz
        self.upwind = upwind  # the eq 17 sweep: the robots keep moving up-wind
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.ticks = 0

    @property
    def endpoint(self) -> str:
        return self.swarm.endpoint

    @property
    def swarm_id(self) -> str:
        return self.swarm.swarm_id

    @property
    def robot_ids(self) -> list[str]:
        return self.swarm.robot_ids

    def __enter__(self) -> "LiveSim":
        from sim.trial import TrialSetup

        self.swarm.start()
        period = 1.0 / self.tick_hz
        next_t = [time.monotonic()]

        def pace(world) -> None:
            self.ticks = world.tick
            if self._stop.is_set():
                raise StopRun
            next_t[0] += period
            delay = next_t[0] - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t[0] = time.monotonic()

        def run() -> None:
            try:
                self.swarm.run_trial(TrialSetup(seed=1, seconds=1e6, record_trajectory=False,
                                                       upwind=self.upwind), progress=pace)
            except StopRun:
                pass
            except BaseException as exc:  # reported by the tests that need the run
                self.error = exc

        self._thread = threading.Thread(target=run, name="live-sim", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 30
        while self.ticks < 5 and time.monotonic() < deadline and self.error is None:
            time.sleep(0.05)
        assert self.error is None and self.ticks >= 5, f"the sim did not start ticking: {self.error!r}"
        return self

    def world_poses(self) -> dict:
        w = self.swarm.server.world
        return {r: p.copy() for r, p in w.poses().items()}

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(20)
        self.swarm.close()


def swarm_cmd() -> list[str]:
    swarm = Path(sys.executable).with_name("swarm")
    return [str(swarm)] if swarm.exists() else [sys.executable, "-m", "swarmd.cli"]


def run_swarm(*args: str, timeout: float = 60.0, input: str | None = None) -> subprocess.CompletedProcess:
    """`swarm ARGS` as a subprocess (the real entry point), output captured."""
    return subprocess.run(swarm_cmd() + list(args), capture_output=True, text=True, timeout=timeout,
                          input=input, env={**os.environ, "PYTHONUNBUFFERED": "1"}, cwd=REPO)


def ls_json(sim: LiveSim, *extra: str) -> dict:
    """`swarm ls --json`, listening up to 10 s (it prints as soon as every robot has a state and
    a status: the machine may be busy)."""
    proc = run_swarm("ls", "--json", "--endpoint", sim.endpoint, "--listen", "10", *extra)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)
