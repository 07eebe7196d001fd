"""Protocol 2 on the wire: the new messages and fields validate as documented, protocol-1 bodies
still do, and the heartbeat monitor's rules (fresh, stale, late) hold without synchronised clocks."""

import math

import msgpack
import pytest

from swarmd import keys
from swarmd.errors import BadMessage
from swarmd.heartbeat import FORGET_AFTER_S, HeartbeatMonitor
from swarmd.messages import pack, unpack


def raw(body: dict) -> bytes:
    return msgpack.packb({"v": 1, **body})


def test_protocol_version_and_new_keys():
    assert keys.PROTOCOL_VERSION == 3
    assert keys.heartbeat("lab") == "swarm/lab/heartbeat"
    assert keys.ack("lab", "r1") == "swarm/lab/robots/r1/ack"
    assert keys.robot_of(keys.ack("lab", "r1")) == "r1"


def test_control_id_is_optional_and_checked():
    assert unpack("control", raw({"cmd": "stop", "params": {}}))["id"] is None
    assert unpack("control", raw({"cmd": "stop", "params": {}, "id": "stop-1a:b.c_d"}))["id"] == "stop-1a:b.c_d"
    for bad in ("", "x" * 65, "has space", 7):
        with pytest.raises(BadMessage) as info:
            unpack("control", raw({"cmd": "stop", "id": bad}))
        assert info.value.cause == "bad_field"


def test_ack():
    good = {"robot": "r1", "t": 1.0, "id": "estop-1", "cmd": "estop", "ok": True}
    assert unpack("ack", pack("ack", good))["detail"] == ""
    assert unpack("ack", raw(dict(good, cmd="pose_fix", ok=False, detail="nope")))["detail"] == "nope"
    for field, value in (("cmd", "dance"), ("ok", 1), ("detail", "x" * 300), ("robot", "a/b")):
        with pytest.raises(BadMessage):
            unpack("ack", raw(dict(good, **{field: value})))


def test_heartbeat_fields():
    hb = {"t": 1.5, "seq": 3, "source": "supervisor-lab-12", "period_s": 0.2}
    assert unpack("heartbeat", raw(hb))["estop"] is None
    assert unpack("heartbeat", raw(dict(hb, estop="estop-9")))["estop"] == "estop-9"
    for field, value in (("period_s", 0.0), ("period_s", 11.0), ("seq", -1), ("source", "a b"),
                         ("t", math.nan), ("estop", "")):
        with pytest.raises(BadMessage):
            unpack("heartbeat", raw(dict(hb, **{field: value})))


def test_pose_fix_id_and_source():
    fix = unpack("pose_fix", raw({"t": 1.0, "pose": [1, 2, 0.5], "id": "pose-1", "source": "swarm-pose"}))
    assert fix["pose"] == [1.0, 2.0, 0.5] and fix["id"] == "pose-1"
    assert unpack("pose_fix", raw({"t": 1.0, "pose": [1, 2, 0.5]}))["id"] is None  # protocol 1 body


def test_status_of_an_old_agent_and_the_new_fields():
    old = {"robot": "r1", "t": 2.0, "running": True, "estop": False, "overruns": 0, "loops": 10, "drops": {}}
    st = unpack("status", raw(old))
    assert st["faults"] == [] and st["battery"] is None and st["moving_allowed"] is None
    assert st["last_heartbeat_age_s"] is None and st["clock_skew"] == {}
    new = dict(old, wall_t=1e9, faults=["stale:wind", "no_pose_fix"], moving_allowed=False,
               battery={"voltage_v": 16.1, "charge_mah": 2400, "capacity_mah": 2696, "percent": 89.0,
                        "charging_state": "not charging"},
               drivers={"roomba": "ok", "urg": "serial"}, pose_source="odometry:none",
               last_heartbeat_age_s=0.1, last_wind_age_s=None, clock_skew={"heartbeat": 3})
    st = unpack("status", pack("status", new))
    assert st["faults"] == ["stale:wind", "no_pose_fix"] and st["battery"]["voltage_v"] == 16.1
    for field, value in (("faults", "stale"), ("faults", [1]), ("battery", {"v": math.inf}),
                         ("drivers", {"roomba": 1}), ("moving_allowed", "yes"), ("last_heartbeat_age_s", -1.0),
                         ("clock_skew", {"x": -1})):
        with pytest.raises(BadMessage):
            unpack("status", raw(dict(new, **{field: value})))


# ---------------------------------------------------------------- the heartbeat monitor

def hb(seq, source="s1", period=0.2):
    return {"t": 0.0, "seq": seq, "source": source, "period_s": period, "estop": None}


def test_monitor_fresh_stale_and_age():
    m = HeartbeatMonitor(1.0)
    assert not m.alive(100.0) and m.age(100.0) is None
    assert m.offer(hb(10), now=100.0) == "fresh"
    assert m.offer(hb(11), now=100.2) == "fresh"
    assert m.offer(hb(11), now=100.25) == "stale"  # a duplicate
    assert m.offer(hb(5), now=100.3) == "stale"  # a reordered or replayed old one
    assert m.alive(101.1) and not m.alive(101.3)  # 1 s after the freshest was sent
    assert m.age(101.2) == pytest.approx(1.0)


def test_monitor_judges_lateness_by_the_senders_periods_not_its_clock():
    m = HeartbeatMonitor(1.0)
    for k in range(10):  # a steady sender: transit ~ constant
        assert m.offer(hb(k), now=50.0 + 0.2 * k + 0.01) == "fresh"
    # seq 10 and 11 held up 3 s by a retransmitting link, delivered in a burst with seq 12
    assert m.offer(hb(10), now=50.0 + 0.2 * 10 + 3.0) == "late"
    assert m.offer(hb(11), now=50.0 + 0.2 * 10 + 3.0) == "late"
    assert not m.alive(50.0 + 0.2 * 10 + 3.0)  # nothing late keeps a robot moving
    # a delay under the timeout counts, but from when it was sent: it expires sooner
    assert m.offer(hb(30), now=50.0 + 0.2 * 30 + 0.81) == "fresh"
    assert m.age(50.0 + 0.2 * 30 + 0.81) == pytest.approx(0.8)
    assert not m.alive(50.0 + 0.2 * 30 + 0.81 + 0.25)


def test_monitor_any_fresh_source_counts_and_a_restarted_sender_is_heard_again():
    m = HeartbeatMonitor(1.0)
    assert m.offer(hb(1000, "a"), now=10.0) == "fresh"
    assert m.offer(hb(3, "b"), now=10.5) == "fresh"
    assert m.last_source == "b" and m.alive(11.4)
    # "a" restarts with the same name: its seq starts again at 0; heard again once forgotten
    assert m.offer(hb(0, "a"), now=12.0) == "stale"
    t = 10.0 + FORGET_AFTER_S + 0.5
    assert m.offer(hb(0, "a"), now=t) == "fresh"
    # a sender that changes its period starts afresh too
    assert m.offer(hb(1, "b", period=0.5), now=t + 0.1) == "fresh"
