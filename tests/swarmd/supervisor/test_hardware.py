"""Hardware mode over real Zenoh sessions on loopback. The robots' side is played by a test peer
that speaks the wire contract the agents speak (liveliness token, states, events, control and
pose fixes acknowledged on robots/<r>/ack); real agents on emulated robots run a campaign in
tests/netns/test_rehearsal_netns.py."""

import json
import math
import threading
import time

import pytest

from swarmd import keys
from swarmd.bus import open_session
from swarmd.messages import pack, unpack
from swarmd.supervisor.campaign import execute
from swarmd.supervisor.hardware import HardwareRunner, release_poses
from swarmd.supervisor.records import CampaignStore
from swarmd.supervisor.spec import spec_from_dict
from swarmd.zenoh_config import free_tcp_port, loopback_settings

REGION = {"xmin": 3.2, "xmax": 3.6, "ymin": 0.4, "ymax": 2.6}


def _spec(endpoint, repetitions=1, **hardware):
    return spec_from_dict({
        "name": "hw", "master_seed": 1, "repetitions": repetitions, "mode": "hardware",
        "arena": {"width_m": 4, "height_m": 3}, "source": {"xy": [0.4, 1.5]},
        "wind": {"speeds_mps": [0.6], "direction_rad": 0.25},
        "swarm": {"robots": [3], "formations": ["line"], "d1_m": [0.5], "release_region": REGION},
        "trial": {"time_limit_s": 5, "max_formation_s": 10, "established": {"hold_s": 0.5}},
        "hardware": {"swarm_id": "lab", "robot_ids": ["a", "b", "c"], "join_timeout_s": 5, "ack_timeout_s": 2,
                     "zenoh": {"mode": "peer", "listen": [endpoint], "gossip": False}, **hardware},
    })


class Robots:
    """Three robots that, once started, stand in a cross-wind line 0.5 m apart; robot b reports a
    detection 1.5 s after the start. They acknowledge every command and pose fix with an id."""

    def __init__(self, endpoint, estop_after_s=None):
        self.s = open_session(loopback_settings(connect=[endpoint]))
        self.tokens = [self.s.liveliness().declare_token(keys.liveliness("lab", r)) for r in "abc"]
        self.started = threading.Event()
        self.commands = []
        self.fixes = {}
        self.winds = []
        self.heartbeats = []
        self.estop_after_s = estop_after_s
        self.lock = threading.Lock()
        self.subs = [
            self.s.declare_subscriber(keys.control("lab"), lambda smp: self._on_control(smp, "abc")),
            self.s.declare_subscriber("swarm/lab/robots/*/control",
                                      lambda smp: self._on_control(smp, keys.robot_of(str(smp.key_expr)))),
            self.s.declare_subscriber("swarm/lab/robots/*/pose_fix", self._on_fix),
            self.s.declare_subscriber(keys.wind("lab"), lambda smp: self.winds.append(unpack("wind", smp.payload.to_bytes()))),
            self.s.declare_subscriber(keys.heartbeat("lab"),
                                      lambda smp: self.heartbeats.append(unpack("heartbeat", smp.payload.to_bytes()))),
        ]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _ack(self, robot, cid, cmd):
        self.s.put(keys.ack("lab", robot), pack("ack", {"robot": robot, "t": time.time(), "id": cid, "cmd": cmd,
                                                        "ok": True, "detail": ""}))

    def _on_control(self, sample, robots):
        msg = unpack("control", sample.payload.to_bytes())
        with self.lock:
            if robots == "abc" or robots == "a":  # one entry per command, not per robot
                self.commands.append(msg["cmd"])
        if msg["cmd"] == "start":
            self.t_start = time.time()
            self.started.set()
        elif msg["cmd"] == "stop":
            self.started.clear()
        for r in robots:
            if msg["id"]:
                self._ack(r, msg["id"], msg["cmd"])

    def _on_fix(self, sample):
        robot = keys.robot_of(str(sample.key_expr))
        fix = unpack("pose_fix", sample.payload.to_bytes())
        self.fixes[robot] = fix["pose"]
        self._ack(robot, fix["id"], "pose_fix")

    def _loop(self):
        seq = 0
        detected = estopped = False
        while not self.stop.is_set():
            time.sleep(0.1)
            if not self.started.is_set():
                continue
            seq += 1
            for i, r in enumerate("abc"):
                self.s.put(keys.state("lab", r), pack("state", {
                    "robot": r, "seq": seq, "t": time.time(), "pose": [3.4, 1.0 + 0.5 * i, 0.0],
                    "wind": [0.6, 0.0], "gas": 0.0, "detection": False}))
            self.s.put(keys.state("lab", "a"), b"\x00garbage")  # a bad message: counted, dropped
            since = time.time() - self.t_start
            if self.estop_after_s is not None and not estopped and since > self.estop_after_s:
                estopped = True
                self.s.put(keys.event("lab", "c"), pack("event", {"robot": "c", "t": time.time(),
                                                                 "kind": "estop", "detail": ""}))
            if self.estop_after_s is None and not detected and since > 1.5:
                detected = True
                self.s.put(keys.event("lab", "b"), pack("event", {"robot": "b", "t": time.time(),
                                                                 "kind": "detection", "detail": "gas"}))

    def close(self):
        self.stop.set()
        self.thread.join(2)
        self.s.close()


def test_release_poses_are_drawn_from_the_seed_inside_the_region():
    region = (3.2, 3.6, 0.4, 2.6)
    a = release_poses(region, ["c", "a", "b"], seed=11, min_separation_m=0.4)
    assert a == release_poses(region, ["a", "b", "c"], seed=11, min_separation_m=0.4)
    assert a != release_poses(region, ["a", "b", "c"], seed=12, min_separation_m=0.4)
    for x, y, th in a.values():
        assert 3.2 <= x <= 3.6 and 0.4 <= y <= 2.6 and -math.pi <= th <= math.pi
    pts = list(a.values())
    assert min(math.dist(p[:2], q[:2]) for i, p in enumerate(pts) for q in pts[i + 1:]) >= 0.4
    with pytest.raises(Exception, match="cannot place 3 robots 5 m apart"):
        release_poses(region, ["a", "b", "c"], seed=1, min_separation_m=5.0)


def test_hardware_trial_places_the_robots_and_records_events_and_success(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    spec = _spec(endpoint)
    prompts = []
    with CampaignStore(tmp_path / "hw.sqlite") as store:
        cid = store.create_campaign(spec)
        runner = HardwareRunner(spec, store, operator=lambda p: prompts.append(p) or "")
        robots = Robots(endpoint)
        try:
            (trial,) = store.pending(cid)
            attempt = store.mark_running(trial.id)
            result = runner.run(trial, attempt)
            store.record_result(trial.id, result, attempt)
            placement = dict(runner.placement)
        finally:
            robots.close()
            runner.close()
        # the prompt lists every robot's release pose; the fixes sent are those poses
        assert prompts and "place the 3 robots" in prompts[0]
        for r, (x, y, th) in placement.items():
            assert f"{r}: x {x:.2f} m, y {y:.2f} m, heading {th:+.2f} rad" in prompts[0]
        assert robots.fixes == {r: list(v) for r, v in placement.items()}
        assert placement == release_poses(tuple(REGION.values()), ["a", "b", "c"], trial.seed, 0.4)
        assert result.established and 0.4 <= result.time_to_formation_s < 3
        assert result.success and result.detecting_robot == "b"
        assert result.dropped_messages >= 1
        assert robots.commands[:3] == ["stop", "params", "start"] and "stop" in robots.commands[3:]
        # the trial's wind (0.6 m/s towards 0.25 rad) and the heartbeat ran during the trial
        u, v = robots.winds[-1]["wind"]
        assert math.hypot(u, v) == pytest.approx(0.6) and math.atan2(v, u) == pytest.approx(0.25)
        assert len(robots.heartbeats) >= 5 and robots.heartbeats[-1]["source"].startswith("supervisor-")
        events = store.events(trial.id)
        assert [(e["robot"], e["kind"]) for e in events] == [("b", "detection")]
        assert store.counts(cid) == {"total": 1, "done": 1, "successes": 1}
        assert len(store.trajectory(trial.id)) >= 3


def test_an_estop_ends_the_trial_and_is_recorded(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    spec = _spec(endpoint, repetitions=2, wind={"source": "none"})
    prompts = []

    def operator(prompt):
        prompts.append(prompt)
        return "q" if len(prompts) > 1 else ""

    with CampaignStore(tmp_path / "hw.sqlite") as store:
        cid = store.create_campaign(spec)
        runner = HardwareRunner(spec, store, operator=operator)
        robots = Robots(endpoint, estop_after_s=1.0)
        try:
            counts = execute(store, cid, runner, progress=False)
        finally:
            robots.close()
            runner.close()
        assert counts["interrupted"] and counts["done"] == 1  # the e-stopped trial is recorded
        first, second = store.trials(cid)
        assert first["status"] == "done" and not first["success"] and second["status"] != "done"
        (outcome,) = store.db.execute("SELECT outcome_json FROM trial WHERE id = ?", (first["id"],)).fetchone()
        assert json.loads(outcome)["estopped"] == "c reported an e-stop"
        assert json.loads(first["faults_json"]) == ["c: estop"]
        assert first["wall_seconds"] < 5  # ended by the e-stop, not by the time limit
        assert ("c", "estop") in [(e["robot"], e["kind"]) for e in store.events(first["id"])]
        assert not robots.winds  # wind.source = "none": another process publishes it
        assert len(prompts) == 2  # the second trial's prompt was answered "q"


class FlickeringRobots(Robots):
    """The same line; robot c's sensor detects in every other state it sends (a rate of 0.5)."""

    def _loop(self):
        seq = 0
        while not self.stop.is_set():
            time.sleep(0.1)
            if not self.started.is_set():
                continue
            seq += 1
            for i, r in enumerate("abc"):
                self.s.put(keys.state("lab", r), pack("state", {
                    "robot": r, "seq": seq, "t": time.time(), "pose": [3.4, 1.0 + 0.5 * i, 0.0],
                    "wind": [0.6, 0.0], "gas": 0.0, "detection": r == "c" and seq % 2 == 0}))


def test_hardware_trial_judged_by_the_fused_rule_on_the_states(tmp_path):
    """The supervisor keeps the same window as the simulator (swarmd.rules): each robot's states in
    the minute after the formation are its samples."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    spec = _spec(endpoint)
    spec = spec.model_copy(update={"trial": spec.trial.model_copy(update={"success": "fused", "time_limit_s": 3.0})})
    with CampaignStore(tmp_path / "hw.sqlite") as store:
        cid = store.create_campaign(spec)
        runner = HardwareRunner(spec, store, operator=lambda p: "")
        robots = FlickeringRobots(endpoint)
        try:
            (trial,) = store.pending(cid)
            assert trial.params["rule"] == "fused"
            attempt = store.mark_running(trial.id)
            result = runner.run(trial, attempt)
        finally:
            robots.close()
            runner.close()
    window = result.outcome["window"]
    rates = dict(zip("abc", window["rates"]))
    assert rates["a"] == rates["b"] == 0.0 and 0.35 < rates["c"] < 0.65 and min(window["samples"]) >= 20
    assert result.outcome["rules"] == {"fused": True, "per-robot": True, "any-robot": True}
    assert result.outcome["rule"] == "fused" and result.success
    assert result.wall_seconds >= result.time_to_formation_s + 3.0  # the whole window, not the first detection
