"""A stalled control loop stops the wheels (the agent's watchdog thread), whatever the driver.

The body here is a minimal Driver written for the test: it counts stop() calls and can be made to
hang inside observe(), which is how a stuck device read looks to the agent."""

import threading
import time

import numpy as np

from swarmd.driver import Command, Driver, Observation
from swarmd.agent import Agent
from swarmd.bus import open_session
from swarmd.config import load_config_dict
from swarmd.zenoh_config import free_tcp_port, loopback_settings


class HangingBody(Driver):
    lockstep = False

    def __init__(self):
        self.hang = threading.Event()
        self.release = threading.Event()
        self.stops: list[float] = []
        self.last_cmd = Command(0.0, 0.0)

    def observe(self, timeout):
        if self.hang.is_set():
            self.release.wait(10)
        time.sleep(0.02)
        return Observation(t=time.monotonic(), pose=np.zeros(3), velocity=np.zeros(2), wind=np.array([1.0, 0.0]),
                           gas=0.0, detection=False, ranges=np.zeros(0), range_angles=np.zeros(0))

    def act(self, cmd):
        self.last_cmd = cmd

    def stop(self):
        self.stops.append(time.monotonic())
        self.last_cmd = Command(0.0, 0.0)


def test_stalled_loop_stops_the_wheels_and_reports():
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_session(loopback_settings("router", listen=[ep]))
    cfg = load_config_dict({"robot_id": "w1", "swarm_id": "wd", "zenoh": {"mode": "client", "connect": [ep]},
                            "agent": {"stale_sensor_s": 0.3, "watchdog": False}})
    body = HangingBody()
    seen = []
    sub = router.declare_subscriber("swarm/wd/robots/w1/event", lambda s: seen.append(s.payload.to_bytes()))
    agent = Agent(cfg, driver=body)
    agent.start()
    loop = threading.Thread(target=agent.run, daemon=True)
    loop.start()
    try:
        time.sleep(0.5)
        n_before = len(body.stops)
        t0 = time.monotonic()
        body.hang.set()
        deadline = t0 + 3
        while len(body.stops) == n_before and time.monotonic() < deadline:
            time.sleep(0.01)
        assert len(body.stops) > n_before, "the watchdog never stopped the wheels"
        delay = body.stops[n_before] - t0
        assert delay < 0.3 + 0.3, delay  # within stale_sensor_s plus one watchdog check
        time.sleep(0.2)
        assert any(b"loop_stalled" in m for m in seen)
    finally:
        body.release.set()
        agent.stopping.set()
        loop.join(5)
        agent.close()
        sub.undeclare()
        router.close()


class FailingActBody(HangingBody):
    """act() raises like a serial port unplugged in the middle of a write."""

    def act(self, cmd):
        from swarmd.driver import DriverFault

        raise DriverFault("serial:roomba", "write failed: unplugged?")


def test_fault_in_act_stops_and_reports_without_crashing():
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_session(loopback_settings("router", listen=[ep]))
    cfg = load_config_dict({"robot_id": "w2", "swarm_id": "wd", "zenoh": {"mode": "client", "connect": [ep]},
                            "agent": {"watchdog": False}})
    body = FailingActBody()
    agent = Agent(cfg, driver=body)
    agent.start()
    loop = threading.Thread(target=agent.run, daemon=True)
    loop.start()
    try:
        time.sleep(0.5)
        assert loop.is_alive() and not agent.crashed
        assert len(body.stops) >= 3  # every failed act() was followed by a stop
        assert "serial:roomba" in agent._faults
    finally:
        agent.stopping.set()
        loop.join(5)
        agent.close()
        router.close()
