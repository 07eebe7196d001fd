"""A robot lab on loopback: a Zenoh router (the station), a sim World stepped in real time behind
pty device emulators, and real swarmd agents on the real hardware driver, in this process
(`Station.agent`, fast to start) or as `swarmd` processes (`Station.spawn`, for systemd's view)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from sim.emulators import EmulatedRobot, driver_config, toml_text
from sim.emulators.realtime import RealtimeLoop
from sim.world import World
from swarmd import keys
from swarmd.bus import open_session
from swarmd.messages import DropCounter, receive_sample
from swarmd.zenoh_config import ZenohSettings, free_tcp_port, loopback_settings

REPO = Path(__file__).resolve().parents[2]
SWARM = "lab"
WIND = 1.0


def wait_for(cond, timeout: float, step: float = 0.02, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(step)
    v = cond()
    if not v:
        raise AssertionError(f"{what} not met within {timeout:g} s")
    return v


class Listener:
    """Everything the robots publish that a test looks at: events, status, acks (validated)."""

    def __init__(self, session, swarm: str = SWARM):
        self.drops = DropCounter()
        self.lock = threading.Lock()
        self.events: list[dict] = []
        self.status: dict[str, dict] = {}
        self.acks: list[dict] = []
        self.heartbeats: list[dict] = []
        self.subs = [
            session.declare_subscriber(keys.event_all(swarm), lambda s: self._add("event", s, self.events)),
            session.declare_subscriber(keys.ack_all(swarm), lambda s: self._add("ack", s, self.acks)),
            session.declare_subscriber(keys.status_all(swarm), self._on_status),
            session.declare_subscriber(keys.heartbeat(swarm), lambda s: self._add("heartbeat", s, self.heartbeats)),
        ]

    def _add(self, kind, sample, into) -> None:
        msg = receive_sample(kind, sample, self.drops)
        if msg is not None:
            with self.lock:
                into.append(msg)

    def _on_status(self, sample) -> None:
        st = receive_sample("status", sample, self.drops)
        if st is not None:
            with self.lock:
                self.status[st["robot"]] = st

    def find(self, kind: str, robot: str | None = None, detail: str | None = None) -> list[dict]:
        with self.lock:
            return [e for e in self.events if e["kind"] == kind and (robot is None or e["robot"] == robot)
                    and (detail is None or e["detail"].startswith(detail))]

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


class AgentThread:
    """A swarmd Agent (the real class, on the real hardware driver) running in a thread."""

    def __init__(self, cfg: dict):
        import drivers  # noqa: F401  (driver kinds)
        from swarmd.agent import Agent
        from swarmd.config import load_config_dict

        self.agent = Agent(load_config_dict(cfg))
        self.agent.start()
        self.thread = threading.Thread(target=self.agent.run, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.agent.driver.stop()
        self.agent.stopping.set()
        self.thread.join(5)
        self.agent.close()


class Station:
    def __init__(self, tmp_path: Path, robots: dict[str, tuple[float, float, float]], wind: float = WIND):
        self.tmp = tmp_path
        self.endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        self.session = open_session(ZenohSettings(mode="router", listen=[self.endpoint], gossip=False))
        self.world = World({"arena": {"width_m": 12.0, "height_m": 10.0}, "wind": {"speed_mps": wind},
                            "plume": {"source_xy": [1.0, 5.0]}}, seed=4)
        for rid, pose in robots.items():
            self.world.add_robot(rid, pose)
        self.ems = {rid: EmulatedRobot(self.world, rid) for rid in self.world.robot_ids}
        self.loop = RealtimeLoop(self.world, self.ems, session=None).start()
        self.listener = Listener(self.session)
        self.agents: list[AgentThread] = []
        self.procs: list[subprocess.Popen] = []

    def config(self, rid: str, *, initial: bool = True, wind: str = "fixed", **agent) -> dict:
        driver = driver_config(self.ems[rid])
        if wind == "fixed":
            driver["wind"] = {"source": "fixed", "speed_mps": WIND, "direction_rad": 0.0}
        if not initial:
            driver["pose"] = {"source": "odometry"}
        return {"robot_id": rid, "swarm_id": SWARM, "driver": driver, "law": {"name": "eq9"},
                "zenoh": {"mode": "client", "connect": [self.endpoint], "gossip": False},
                "agent": {"autostart": True, "watchdog": False, **agent}}

    def agent(self, rid: str, **kw) -> AgentThread:
        a = AgentThread(self.config(rid, **kw))
        self.agents.append(a)
        return a

    def spawn(self, rid: str, env: dict | None = None, **kw) -> subprocess.Popen:
        path = self.tmp / f"{rid}.toml"
        path.write_text(toml_text(self.config(rid, **kw)))
        log = open(self.tmp / f"{rid}.log", "ab")
        p = subprocess.Popen([sys.executable, "-m", "swarmd.cli.agent_main", "--config", str(path)],
                             stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, cwd=REPO,
                             env={**os.environ, "PYTHONPATH": str(REPO), **(env or {})})
        self.procs.append(p)
        return p

    def client(self):
        return open_session(loopback_settings("client", connect=[self.endpoint]))

    def wheels(self, rid: str) -> tuple[int, int]:
        r = self.ems[rid].roomba
        return r.left_mm_s, r.right_mm_s

    def still(self, rid: str) -> bool:
        return self.wheels(rid) == (0, 0)

    def bus_args(self) -> list[str]:
        return ["--endpoint", self.endpoint, "--swarm", SWARM]

    def close(self) -> None:
        for a in self.agents:
            a.close()
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.loop.stop()
        for em in self.ems.values():
            em.close()
        self.listener.close()
        self.session.close()


RELEASE = {"r1": (6.0, 4.6, math.pi / 2), "r2": (6.1, 5.4, math.pi / 2)}
