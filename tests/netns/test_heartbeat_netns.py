"""The dead-man heartbeat across network namespaces (issue 14, item 3): no robot keeps moving
without a heartbeat, under a partitioned link, a lossy (flapping) link, or a dead sender.

Three robot laptops (hosts 1-3, one robot each) and the operator's station (this namespace,
joined to the bridge) run the real thing: `swarmd` on the real hardware driver against pty
emulators of one real-time World (in this process), a Zenoh router on the station, and
`swarm heartbeat` (the real CLI) on the station. The robots sweep up-wind (eq 17) once in line and
do not hold when alone (hold_when_alone = false), so without the heartbeat a cut-off robot would
keep driving. Wheels are read at the Roomba emulators (the Drive Direct speeds last received).

`tc netem` is not available in this kernel, so the lossy link is a flapping one: the bridge port
goes down and up at random (down alternately 0.3-0.9 s and 1.7-1.9 s, under the 2 s lease;
up 0.2-0.6 s). Zenoh runs over TCP: a short outage
delays heartbeats (retransmitted later) rather than losing them, and the robot must not count a
late one. The invariant checked every 20 ms: once the link has been down for longer than the
heartbeat timeout plus a margin, the robot's wheels are stopped.
"""

from __future__ import annotations

import math
import os
import random
import subprocess
import sys
import threading
import time

import pytest

from agent_hosts import REPO, AgentProcess
from sim.emulators import EmulatedRobot, driver_config, toml_text
from sim.emulators.realtime import RealtimeLoop
from sim.world import World
from swarmd.bus import open_session
from swarmd.zenoh_config import ZenohSettings

SWARM = "hbx"
TIMEOUT_S = 1.0  # agent.heartbeat_timeout_s (the hardware default)
MARGIN_S = 0.6  # a control period, the emulator's pty, a loaded 2-core machine
RELEASE = {"r1": (6.0, 4.3), "r2": (6.15, 4.75), "r3": (5.9, 5.2)}
HOST_OF = {"r1": 1, "r2": 2, "r3": 3}


def still(em) -> bool:
    return em.roomba.left_mm_s == 0 and em.roomba.right_mm_s == 0


def wait(cond, timeout, what, step=0.01):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return time.monotonic()
        time.sleep(step)
    raise AssertionError(f"{what}: not within {timeout} s")


def test_no_robot_keeps_moving_without_a_heartbeat(lan, tmp_path):
    station = lan.attach_station()
    endpoint = f"tcp/{station}:7447"
    router = open_session(ZenohSettings(mode="router", listen=[endpoint], gossip=False, lease_ms=2000))
    world = World({"arena": {"width_m": 12.0, "height_m": 10.0}, "wind": {"speed_mps": 1.0},
                   "plume": {"source_xy": [1.0, 5.0]}}, seed=5)
    for rid, (x, y) in RELEASE.items():
        world.add_robot(rid, (x, y, math.pi / 2))
    ems = {rid: EmulatedRobot(world, rid) for rid in world.robot_ids}
    loop = RealtimeLoop(world, ems, session=None).start()
    agents: dict[str, AgentProcess] = {}
    heartbeat = None
    try:
        for rid in RELEASE:
            driver = driver_config(ems[rid])
            driver["wind"] = {"source": "fixed", "speed_mps": 1.0, "direction_rad": 0.0}
            cfg = {"robot_id": rid, "swarm_id": SWARM, "driver": driver, "law": {"name": "eq9"},
                   "control": {"upwind": True},
                   "zenoh": {"mode": "client", "connect": [endpoint], "lease_ms": 2000},
                   "agent": {"autostart": True, "watchdog": False, "hold_when_alone": False}}
            path = tmp_path / f"{rid}.toml"
            path.write_text(toml_text(cfg))
            agents[rid] = AgentProcess(lan.ns(HOST_OF[rid]), path, tmp_path / f"{rid}.log")
        for a in agents.values():
            a.wait_up(30)
        # no heartbeat yet: nobody drives
        for rid, a in agents.items():
            a.wait("fault", "heartbeat_lost", timeout=10, exact=True)
        time.sleep(0.5)
        assert all(still(em) for em in ems.values())

        heartbeat = subprocess.Popen(
            [sys.executable, "-m", "swarmd.cli", "heartbeat", "--endpoint", endpoint, "--swarm", SWARM,
             "--source", "station"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=REPO,
            env={**os.environ, "PYTHONPATH": str(REPO)})
        assert "swarm heartbeat: every 0.2 s" in heartbeat.stderr.readline()
        for rid, a in agents.items():
            a.wait("fault_cleared", "heartbeat_lost", timeout=10, exact=True)
        wait(lambda: all(not still(em) for em in ems.values()), 15, "every robot driving")

        # ---- partition: r3's laptop drives out of Wi-Fi range
        t_cut = time.monotonic()
        lan.cut(3)
        t_stop = wait(lambda: still(ems["r3"]), TIMEOUT_S + MARGIN_S + 0.5, "r3 stopped after the cut", step=0.005)
        print(f"measure[partition]: r3 stopped {t_stop - t_cut:.2f} s after its link was cut (timeout {TIMEOUT_S} s)")
        agents["r3"].wait("fault", "heartbeat_lost", after=t_cut, timeout=2, exact=True)
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:  # stays stopped while cut off
            assert still(ems["r3"])
            time.sleep(0.02)
        for rid in ("r1", "r2"):  # still hearing the heartbeat: they were not stopped by it
            assert agents[rid].find("fault", "heartbeat_lost", after=t_cut, exact=True) is None
        lan.heal(3)
        agents["r3"].wait("fault_cleared", "heartbeat_lost", after=t_cut, timeout=15, exact=True)
        print(f"measure[partition]: r3 heard the heartbeat again {time.monotonic() - t_cut:.2f} s after the cut")

        # ---- lossy link: r2's link flaps at random
        rng = random.Random(14)
        link = {"up": True, "since": time.monotonic()}
        samples: list[tuple[float, bool, float, bool]] = []  # (t, link up, down since, wheels still)
        stop = threading.Event()

        def sample():
            while not stop.is_set():
                now = time.monotonic()
                samples.append((now, link["up"], link["since"], still(ems["r2"])))
                time.sleep(0.02)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        t_flap = time.monotonic()
        long_outages = 0
        try:
            k = 0
            while time.monotonic() - t_flap < 9.0:
                # alternately short and long outages, all under the 2 s lease (the session survives)
                down_s = rng.uniform(0.3, 0.9) if k % 2 == 0 else rng.uniform(1.7, 1.9)
                k += 1
                link.update(up=False, since=time.monotonic())
                lan.cut(2)
                time.sleep(down_s)
                lan.heal(2)
                link.update(up=True, since=time.monotonic())
                long_outages += down_s > TIMEOUT_S + MARGIN_S
                time.sleep(rng.uniform(0.2, 0.6))
        finally:
            lan.heal(2)
            stop.set()
            sampler.join()
        must_stop = [(t, s) for t, up, since, s in samples if not up and t - since > TIMEOUT_S + MARGIN_S]
        moving = [t - t_flap for t, s in must_stop if not s]
        print(f"measure[flapping]: {long_outages} outages longer than {TIMEOUT_S + MARGIN_S:.1f} s, "
              f"{len(must_stop)} samples past that point, wheels turning in {len(moving)} of them")
        assert long_outages >= 2 and must_stop and not moving, moving[:5]
        stops = len([e for e in agents["r2"].events if e.t > t_flap and e.kind == "fault" and e.detail == "heartbeat_lost"])
        print(f"measure[flapping]: r2 reported heartbeat_lost {stops} times")

        # ---- the sender dies (SIGKILL: no goodbye): everyone stops
        wait(lambda: not still(ems["r1"]) or not still(ems["r2"]) or not still(ems["r3"]), 10, "someone driving")
        t_kill = time.monotonic()
        heartbeat.kill()
        heartbeat.wait(5)
        t_all = wait(lambda: all(still(em) for em in ems.values()), TIMEOUT_S + MARGIN_S + 0.5,
                     "every robot stopped after the sender died", step=0.005)
        print(f"measure[sender killed]: every wheel stopped {t_all - t_kill:.2f} s after the heartbeat sender died")
        for a in agents.values():
            assert a.alive(), a.tail()
    finally:
        if heartbeat is not None and heartbeat.poll() is None:
            heartbeat.kill()
            heartbeat.wait(5)
        for a in agents.values():
            a.stop()
        loop.stop()
        for em in ems.values():
            em.close()
        router.close()
