"""The agent's side of protocol 2 on real agents (the real Agent on the real hardware driver,
pty device emulators, a real loopback Zenoh router): the dead-man heartbeat, acknowledged control,
pose fixes, the e-stop latch in the heartbeat, clock-skew flags and the status fields."""

import math
import threading
import time

import msgpack
import pytest

from deploy_rig import SWARM, Station, wait_for
from swarmd import keys
from swarmd.heartbeat import HeartbeatSender
from swarmd.messages import pack
from swarmd.station import Commander

#: r1 and r2 bunched cross-wind (0.45 m apart, D1 is 0.72 m); r3 has no initial pose
POSES = {"r1": (6.0, 4.6, math.pi / 2), "r2": (6.1, 5.05, math.pi / 2), "r3": (6.0, 6.0, math.pi / 2)}
TIMEOUT_S = 1.0  # the hardware default agent.heartbeat_timeout_s


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    st = Station(tmp_path_factory.mktemp("lab"), POSES)
    try:
        st.agent("r1")
        st.agent("r2")
        st.commander = Commander(st.session, SWARM, source="test")
        wait_for(lambda: {"r1", "r2"} <= set(st.commander.robots()), 20, what="r1 and r2 up")
        yield st
    finally:
        st.commander.close()
        st.close()


def status(st, rid):
    return st.listener.status.get(rid, {})


def test_no_heartbeat_no_motion_then_bad_heartbeats_change_nothing(lab):
    st = lab
    # 1. No heartbeat yet: held, and the status says why.
    wait_for(lambda: all("heartbeat_lost" in status(st, r).get("faults", []) for r in ("r1", "r2")), 10,
             what="heartbeat_lost in status")
    time.sleep(0.5)
    assert st.still("r1") and st.still("r2")
    assert status(st, "r1")["moving_allowed"] is False and status(st, "r1")["last_heartbeat_age_s"] is None

    # 2. A heartbeat: they move.
    hb = HeartbeatSender(st.session, SWARM, source="hbtest", period_s=0.2).start()
    try:
        wait_for(lambda: all(status(st, r).get("moving_allowed") for r in ("r1", "r2")), 5, what="moving allowed")
        wait_for(lambda: not st.still("r1") or not st.still("r2"), 5, what="wheels turning")
        assert st.listener.find("fault_cleared", "r1", "heartbeat_lost")

        # 3. Malformed and stale heartbeats while the real one runs stop nobody.
        captured = list(st.listener.heartbeats)
        lost_before = len(st.listener.find("fault", detail="heartbeat_lost"))
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:
            st.session.put(keys.heartbeat(SWARM), b"\x00garbage")
            st.session.put(keys.heartbeat(SWARM), msgpack.packb({"v": 1, "t": time.time(), "seq": 1,
                                                                  "source": "hbtest", "period_s": 99.0}))
            st.session.put(keys.heartbeat(SWARM), pack("heartbeat", dict(captured[0])))  # an old seq: stale
            assert not any("heartbeat_lost" in status(st, r)["faults"] for r in ("r1", "r2"))
            time.sleep(0.05)
        assert len(st.listener.find("fault", detail="heartbeat_lost")) == lost_before
    finally:
        t_stop = time.monotonic()
        hb.stop()

    # 4. The heartbeat stops: every wheel stops within the timeout (plus a control period).
    wait_for(lambda: st.still("r1") and st.still("r2"), TIMEOUT_S + 1.0, step=0.005, what="wheels stopped")
    latency = time.monotonic() - t_stop
    print(f"measure[heartbeat]: wheels stopped {latency:.2f} s after the last heartbeat (timeout {TIMEOUT_S} s)")
    assert TIMEOUT_S - 0.3 <= latency
    wait_for(lambda: st.listener.find("fault", "r1", "heartbeat_lost") and st.listener.find("fault", "r2", "heartbeat_lost"),
             2, what="heartbeat_lost events")

    # 5. Replayed (stale) and malformed heartbeats start nobody who should stay stopped.
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        for body in captured[-3:]:
            st.session.put(keys.heartbeat(SWARM), pack("heartbeat", dict(body)))
        st.session.put(keys.heartbeat(SWARM), b"\x92\x01\x02")
        time.sleep(0.05)
        assert st.still("r1") and st.still("r2")
    drops = wait_for(lambda: (d := status(st, "r1").get("drops", {})).get("heartbeat:stale") and d, 3)
    assert drops.get("heartbeat:not_a_map", 0) + drops.get("heartbeat:not_msgpack", 0) > 0
    assert drops.get("heartbeat:bad_field", 0) > 0


@pytest.fixture
def beating(lab):
    hb = HeartbeatSender(lab.session, SWARM, source="hbfix", period_s=0.2).start()
    wait_for(lambda: all(status(lab, r).get("moving_allowed") for r in ("r1", "r2")), 5, what="moving allowed")
    yield lab
    hb.stop()


def test_control_is_acknowledged_applied_once_and_refusals_say_why(beating):
    st, cmd = beating, beating.commander
    out = cmd.control("estop", timeout_s=3)
    assert out.ok and out.targets == ["r1", "r2"], out.lines()
    print(f"measure[estop]: acknowledged by both robots {1000 * max(out.latency_s.values()):.1f} ms after it was sent")
    wait_for(lambda: st.still("r1") and st.still("r2"), 0.2, step=0.005, what="wheels stopped")  # pty latency
    # re-sending the same id: acknowledged every time, applied once
    payload = pack("control", {"cmd": "estop", "t": time.time(), "params": {}, "id": out.id})
    for _ in range(3):
        st.session.put(keys.control(SWARM), payload)
    wait_for(lambda: sum(a["id"] == out.id for a in st.listener.acks) >= 2 + 6, 3, what="re-acks")
    time.sleep(0.3)
    assert len([e for e in st.listener.find("estop") if e["robot"] == "r1"]) == 1

    out = cmd.control("start", timeout_s=3)
    assert out.ok and all(a["detail"] == "" for a in out.acks.values()), out.lines()
    out = cmd.control("params", params={"mu1": -1.0}, timeout_s=3)
    assert out.refused == ["r1", "r2"] and out.acks["r1"]["detail"].startswith("bad_params: control.mu1")
    assert "REFUSED" in out.lines()[0]
    out = cmd.control("params", params={"d1_m": 0.8}, robots=["r2"], timeout_s=3)
    assert out.ok and out.targets == ["r2"]
    out = cmd.control("params", params={"d1_m": None}, timeout_s=3)  # back to the law
    assert out.ok


def test_the_heartbeat_carries_an_estop_to_robots_that_missed_it(beating):
    st, cmd = beating, beating.commander
    # An e-stop went out while these robots could not hear it; a heartbeat sender latched it.
    missed = HeartbeatSender(st.session, SWARM, source="latched", period_s=0.2, estop="estop-missed-1").start()
    try:
        wait_for(lambda: st.still("r1") and st.still("r2") and status(st, "r1").get("estop"), 3, what="e-stopped")
        ack = wait_for(lambda: [a for a in st.listener.acks if a["id"] == "estop-missed-1" and a["robot"] == "r2"], 3)
        assert ack[0]["detail"] == "via heartbeat of latched"
        assert st.listener.find("estop", "r1", "via heartbeat of latched")
        # `start` releases it; the outdated latch in that sender's heartbeat does not e-stop again
        assert cmd.control("start", timeout_s=3).ok
        wait_for(lambda: not status(st, "r1").get("estop") and not status(st, "r2").get("estop"), 3)
        time.sleep(1.0)
        assert not status(st, "r1")["estop"] and not status(st, "r2")["estop"]
    finally:
        missed.stop()


def test_clock_skew_is_counted_and_reported_but_stops_nobody(beating):
    st = beating
    stop = threading.Event()

    def skewed():  # a second sender whose wall clock is 100 s ahead
        seq = 0
        while not stop.wait(0.2):
            seq += 1
            st.session.put(keys.heartbeat(SWARM), pack("heartbeat", {"t": time.time() + 100.0, "seq": seq,
                                                                      "source": "skewed", "period_s": 0.2}))

    lost_before = len(st.listener.find("fault", detail="heartbeat_lost"))
    th = threading.Thread(target=skewed, daemon=True)
    th.start()
    try:
        ev = wait_for(lambda: st.listener.find("clock_skew", "r1"), 3, what="clock_skew event")
        assert ev[0]["detail"].startswith("heartbeat from skewed: its t is +100") and len(ev) == 1
        wait_for(lambda: status(st, "r1").get("clock_skew", {}).get("heartbeat", 0) >= 3, 3)
        assert len(st.listener.find("fault", detail="heartbeat_lost")) == lost_before
        assert "heartbeat_lost" not in status(st, "r1")["faults"]
        assert len(st.listener.find("clock_skew", "r1")) == 1  # at most one event a minute per kind
    finally:
        stop.set()
        th.join()


def test_status_tells_the_truth(beating):
    st = beating
    s = wait_for(lambda: (x := status(st, "r1")) and x.get("battery") and not x["faults"] and x, 5)
    b = s["battery"]
    assert b["voltage_v"] == pytest.approx(16.1, abs=0.05) and b["capacity_mah"] == 2696
    assert b["percent"] == pytest.approx(100 * 2400 / 2696, abs=0.1)
    assert s["pose_source"] == "odometry:initial" and s["faults"] == [] and s["moving_allowed"]
    assert 0 <= s["last_heartbeat_age_s"] < 0.6 and abs(s["wall_t"] - time.time()) < 3
    assert s["last_wind_age_s"] is None  # the robots' wind is fixed in their config, none on the bus


def test_a_robot_without_a_pose_waits_for_its_fix(beating):
    st, cmd = beating, beating.commander
    states = []
    sub = st.session.declare_subscriber(keys.state_own(SWARM, "r3"), lambda s: states.append(s))
    a3 = st.agent("r3", initial=False)
    try:
        wait_for(lambda: "no_pose_fix" in status(st, "r3").get("faults", []), 10, what="no_pose_fix")
        assert status(st, "r3")["pose_source"] == "odometry:none"
        out = cmd.control("start", robots=["r3"], timeout_s=3)
        detail = out.acks["r3"]["detail"]
        assert out.ok and detail.startswith("not moving yet: ") and "no_pose_fix" in detail
        time.sleep(0.5)
        assert st.still("r3") and not states  # it neither moves nor tells the others where it is
        # bad fixes are dropped and counted; the sim driver's refusal is tested via the console
        st.session.put(keys.pose_fix(SWARM, "r3"), msgpack.packb({"v": 1, "t": 0.0, "pose": [1.0, "x", 0.0]}))
        out = cmd.pose_fixes({"r3": POSES["r3"]}, timeout_s=3)
        assert out.ok, out.lines()
        wait_for(lambda: states, 3, what="r3's state")
        wait_for(lambda: status(st, "r3").get("pose_source") == "odometry:fix", 3)
        ev = st.listener.find("pose_fix", "r3")
        assert ev and ev[0]["detail"].startswith("x=6.000 y=6.000 theta=1.571 from test")
        assert status(st, "r3")["drops"].get("pose_fix:bad_field") == 1
        # its odometry restarted from the fix: the pose it publishes is where it stands
        from swarmd.messages import unpack

        last = unpack("state", states[-1].payload.to_bytes())
        assert last["pose"][:2] == pytest.approx(st.world.poses()["r3"][:2], abs=0.05)
        wait_for(lambda: "no_pose_fix" not in status(st, "r3").get("faults", ["no_pose_fix"]), 3)
    finally:
        sub.undeclare()
        a3.close()
        st.agents.remove(a3)
