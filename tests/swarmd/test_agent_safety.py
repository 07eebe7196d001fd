"""Safety behaviour of real agents on the real hardware drivers (emulated devices, real time).

Each rule of issue 6 item 4 is exercised on a running swarm and checked at the wheels, i.e. at the
Drive Direct speeds the Roomba emulators last received, and in the events on Zenoh."""

import signal
import threading
import time

import pytest

from sim.emulated import EmulatedSwarm
from sim.trial import TrialSetup
from swarmd import keys
from swarmd.messages import pack


def wheels_still(em) -> bool:
    return em.roomba.left_mm_s == 0 and em.roomba.right_mm_s == 0


def wait_for(cond, timeout, step=0.002):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(step)
    return cond()


def events(swarm, kind, robot=None):
    return [e for e in list(swarm.server.events) if e["kind"] == kind and (robot is None or e["robot"] == robot)]


@pytest.fixture
def emulated(tmp_path):
    """Three agents on emulated devices, the world stepping in real time in a background thread."""
    swarm = EmulatedSwarm(3, {"wind": {"speed_mps": 1.0}}, seed=3, workdir=tmp_path)
    swarm.start()
    result = {}
    th = threading.Thread(target=lambda: result.setdefault("out", swarm.run_trial(TrialSetup(seed=3, seconds=600))),
                          daemon=True)
    th.start()
    # moving: every robot has been commanded a non-zero speed
    assert wait_for(lambda: all(not wheels_still(em) for em in swarm.emulated.values()), 20, 0.02)
    yield swarm
    swarm.close()


def test_estop_stops_every_robot_within_100_ms(emulated):
    swarm = emulated
    ems = list(swarm.emulated.values())
    t0 = time.monotonic()
    swarm.server.control("estop")
    assert wait_for(lambda: all(wheels_still(em) for em in ems), 1.0)
    latency = time.monotonic() - t0
    print(f"e-stop: every wheel stopped {1000 * latency:.1f} ms after publication")
    assert latency < 0.100
    time.sleep(0.5)  # latched: the loops keep the wheels stopped
    assert all(wheels_still(em) for em in ems)
    assert wait_for(lambda: len(events(swarm, "estop")) == 3, 2.0, 0.05)
    swarm.server.control("start")  # an explicit start releases it
    assert wait_for(lambda: any(not wheels_still(em) for em in ems), 5.0, 0.02)


def test_stale_laser_stops_the_wheels_and_is_an_event(emulated):
    swarm = emulated
    em = swarm.emulated["r01"]
    em.urg.unplug()
    assert wait_for(lambda: wheels_still(em), 3.0)
    assert wait_for(lambda: any(e["detail"].startswith(("stale:urg", "serial:urg")) for e in events(swarm, "fault", "r01")),
                    3.0, 0.05)
    em.urg.replug()
    assert wait_for(lambda: events(swarm, "fault_cleared", "r01"), 10.0, 0.05)


def test_losing_every_peer_holds_position(emulated):
    swarm = emulated
    swarm.kill_agent("r01", signal.SIGKILL)
    swarm.kill_agent("r02", signal.SIGKILL)
    em = swarm.emulated["r00"]
    assert wait_for(lambda: events(swarm, "hold", "r00"), 5.0, 0.05)
    assert wait_for(lambda: wheels_still(em), 1.0)
    time.sleep(0.5)
    assert wheels_still(em)


def test_sigterm_stops_the_wheels_before_exit(emulated):
    swarm = emulated
    em = swarm.emulated["r02"]
    assert not wheels_still(em)
    proc = swarm.procs["r02"]
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(10) == 0
    assert wheels_still(em)
    assert events(swarm, "shutdown", "r02")


def test_estop_from_robot_control_key_stops_one_robot(emulated):
    swarm = emulated
    swarm.session.put(keys.robot_control(swarm.swarm_id, "r00"), pack("control", {"cmd": "estop", "params": {}}))
    assert wait_for(lambda: wheels_still(swarm.emulated["r00"]), 1.0)
    time.sleep(0.3)
    assert not wheels_still(swarm.emulated["r01"]) or not wheels_still(swarm.emulated["r02"])
