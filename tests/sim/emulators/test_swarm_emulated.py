"""End to end: real `swarmd` agent processes drive the sim World through the real hardware
drivers (Roomba OI, URG SCIP 2.0, gas bridge, each on its own pty), wind broadcast on Zenoh
through a loopback router, and the swarm forms its cross-wind line at the law's spacing D1."""

import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from sim.emulators import EmulatedRobot, driver_config, toml_text
from sim.emulators.realtime import RealtimeLoop
from sim.world import World
from swarmd.bus import open_session
from swarmd.control import formation_error
from swarmd.heartbeat import HeartbeatSender
from swarmd.law import resolve_law
from swarmd.zenoh_config import ZenohSettings, free_tcp_port

SWARM = "emu"
N = 3
WIND = 1.0


@pytest.fixture
def swarm(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_session(ZenohSettings(mode="router", listen=[endpoint], gossip=False))
    world = World({"arena": {"width_m": 12.0, "height_m": 10.0}, "wind": {"speed_mps": WIND},
                   "plume": {"source_xy": [1.0, 5.0]}}, seed=2)
    # released cross-wind but bunched (0.45 m apart) and a little staggered along the wind
    for i, (x, y) in enumerate([(6.0, 4.55), (6.15, 5.0), (5.9, 5.45)]):
        world.add_robot(f"r{i}", (x, y, math.pi / 2))
    ems = {rid: EmulatedRobot(world, rid) for rid in world.robot_ids}
    loop = RealtimeLoop(world, ems, router, SWARM).start()
    heartbeat = HeartbeatSender(router, SWARM).start()  # hardware agents move only while they hear it
    procs = []
    for rid, em in ems.items():
        cfg = {"robot_id": rid, "swarm_id": SWARM, "driver": driver_config(em), "law": {"name": "eq9"},
               "zenoh": {"mode": "client", "connect": [endpoint], "gossip": False},
               "agent": {"autostart": True, "watchdog": False}}
        path = tmp_path / f"{rid}.toml"
        path.write_text(toml_text(cfg))
        log = open(tmp_path / f"{rid}.log", "wb")
        procs.append(subprocess.Popen([sys.executable, "-m", "swarmd.cli.agent_main", "--config", str(path)],
                                      stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL))
    yield world, ems, procs, tmp_path
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
    loop.stop()
    heartbeat.stop()
    for em in ems.values():
        em.close()
    router.close()


def test_emulated_swarm_forms_its_cross_wind_line(swarm):
    world, ems, procs, logs = swarm
    d1 = resolve_law("eq9").d1(WIND)
    wind_dir = np.array([1.0, 0.0])
    start = formation_error(np.array([p[:2] for p in world.poses().values()]), wind_dir, d1)
    assert start["gap_max_rel_error"] > 0.3  # not a line at D1 yet
    t0 = time.monotonic()
    deadline = t0 + 60.0
    held = None
    metrics = start
    while time.monotonic() < deadline:
        assert all(p.poll() is None for p in procs), (logs / "r0.log").read_text()[-2000:]
        pos = np.array([p[:2] for p in world.poses().values()])
        metrics = formation_error(pos, wind_dir, d1)
        if metrics["along_wind_spread_m"] <= 0.5 * d1 and metrics["gap_max_rel_error"] <= 0.3:
            held = held or time.monotonic()
            if time.monotonic() - held >= 2.0:
                break
        else:
            held = None
        time.sleep(0.25)
    assert held is not None and time.monotonic() - held >= 2.0, (
        f"no line after 60 s: start {start}, now {metrics}\n" + (logs / "r0.log").read_text()[-1500:])
    assert metrics["error"] < 0.5 * start["error"]
    print(f"line held after {time.monotonic() - t0:.1f} s: start {start}, end {metrics}")
    # the robots moved because their Roomba emulators were told to, through the drivers
    assert all(em.roomba.mode == 2 for em in ems.values())
    assert all(em.roomba.commands_seen.count("DRIVE_DIRECT") > 20 for em in ems.values())


def test_agent_boots_with_its_roomba_unplugged_then_drives_once_plugged_in(tmp_path):
    """Issue 14 item 4, driver side, through a real swarmd process: with the base absent the agent
    still comes up (liveliness token), reports missing:roomba, and once the base is plugged in
    the fault clears and the robot drives."""
    import threading

    from swarmd import keys, messages

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_session(ZenohSettings(mode="router", listen=[endpoint], gossip=False))
    world = World({"arena": {"width_m": 12.0, "height_m": 10.0}, "wind": {"speed_mps": WIND},
                   "plume": {"source_xy": [1.0, 5.0]}}, seed=2)
    world.add_robot("r0", (8.0, 1.5, math.pi / 2))  # out of the plume: it searches, up-wind
    em = EmulatedRobot(world, "r0")
    em.roomba.unplug()
    loop = RealtimeLoop(world, {"r0": em}, router, SWARM).start()
    heartbeat = HeartbeatSender(router, SWARM).start()  # hardware agents move only while they hear it
    events, tokens, lock = [], [], threading.Lock()
    drops = messages.DropCounter()

    def on_event(sample):
        msg = messages.receive_sample("event", sample, drops)
        if msg is not None:
            with lock:
                events.append((msg["kind"], msg["detail"]))

    subs = [router.declare_subscriber(keys.event_all(SWARM), on_event),
            router.liveliness().declare_subscriber(keys.liveliness_all(SWARM), lambda s: tokens.append(str(s.key_expr)),
                                                   history=True)]
    cfg = {"robot_id": "r0", "swarm_id": SWARM, "driver": driver_config(em), "law": {"name": "eq9"},
           "control": {"upwind": True},  # alone, the robot moves only with the up-wind goal (eq 17)
           "zenoh": {"mode": "client", "connect": [endpoint], "gossip": False},
           "agent": {"autostart": True, "watchdog": False}}
    path = tmp_path / "r0.toml"
    path.write_text(toml_text(cfg))
    log = open(tmp_path / "r0.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "swarmd.cli.agent_main", "--config", str(path)],
                            stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)

    def wait(pred, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            assert proc.poll() is None, (tmp_path / "r0.log").read_text()[-2000:]
            with lock:
                if pred():
                    return
            time.sleep(0.05)
        raise AssertionError(f"not in time; events {events}\n" + (tmp_path / "r0.log").read_text()[-2000:])

    try:
        wait(lambda: tokens and ("fault", "missing:roomba") in events, 20.0)
        start = world.poses()["r0"].copy()
        time.sleep(0.5)
        assert np.allclose(world.poses()["r0"], start)  # nothing to drive, nothing moved
        em.roomba.replug()
        wait(lambda: ("fault_cleared", "missing:roomba") in events, 10.0)
        assert em.roomba.mode == 2  # Safe: the driver took control on the new link
        wait(lambda: np.hypot(*(world.poses()["r0"][:2] - start[:2])) > 0.05, 15.0)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        for s in subs:
            s.undeclare()
        loop.stop()
        heartbeat.stop()
        em.close()
        router.close()
