"""Hardware mode over real Zenoh sessions on loopback. The robots' side is played by a test peer
that speaks the wire contract (liveliness token, states, events, control) the agents speak."""

import threading
import time


from swarmd import keys
from swarmd.bus import open_session
from swarmd.messages import pack, unpack
from swarmd.supervisor.hardware import HardwareRunner
from swarmd.supervisor.records import CampaignStore
from swarmd.supervisor.spec import spec_from_dict
from swarmd.zenoh_config import free_tcp_port, loopback_settings


def _spec(endpoint):
    return spec_from_dict({
        "name": "hw", "master_seed": 1, "repetitions": 1, "mode": "hardware",
        "arena": {"width_m": 4, "height_m": 3}, "source": {"xy": [0.4, 1.5]},
        "wind": {"speeds_mps": [0.6]},
        "swarm": {"robots": [3], "formations": ["line"], "d1_m": [0.5],
                  "release_region": {"xmin": 3.2, "xmax": 3.6, "ymin": 0.4, "ymax": 2.6}},
        "trial": {"time_limit_s": 5, "max_formation_s": 10, "established": {"hold_s": 0.5}},
        "hardware": {"swarm_id": "lab", "robot_ids": ["a", "b", "c"], "join_timeout_s": 5,
                     "zenoh": {"mode": "peer", "listen": [endpoint], "gossip": False}},
    })


class Robots:
    """Three robots that, once started, stand in a cross-wind line 0.5 m apart; robot b reports a
    detection 1.5 s after the start."""

    def __init__(self, endpoint):
        self.s = open_session(loopback_settings(connect=[endpoint]))
        self.tokens = [self.s.liveliness().declare_token(keys.liveliness("lab", r)) for r in "abc"]
        self.started = threading.Event()
        self.commands = []
        self.sub = self.s.declare_subscriber(keys.control("lab"), self._on_control)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _on_control(self, sample):
        msg = unpack("control", sample.payload.to_bytes())
        self.commands.append(msg["cmd"])
        if msg["cmd"] == "start":
            self.t_start = time.time()
            self.started.set()

    def _loop(self):
        seq = 0
        detected = False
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
            if not detected and time.time() - self.t_start > 1.5:
                detected = True
                self.s.put(keys.event("lab", "b"), pack("event", {"robot": "b", "t": time.time(),
                                                                 "kind": "detection", "detail": "gas"}))

    def close(self):
        self.stop.set()
        self.thread.join(2)
        self.s.close()


def test_hardware_trial_records_events_and_success(tmp_path):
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
        finally:
            robots.close()
            runner.close()
        assert prompts and "place the 3 robots" in prompts[0]
        assert result.established and 0.4 <= result.time_to_formation_s < 3
        assert result.success and result.detecting_robot == "b"
        assert result.dropped_messages >= 1
        assert robots.commands[:3] == ["stop", "params", "start"] and "stop" in robots.commands[3:]
        events = store.events(trial.id)
        assert [(e["robot"], e["kind"]) for e in events] == [("b", "detection")]
        assert store.counts(cid) == {"total": 1, "done": 1, "successes": 1}
        assert len(store.trajectory(trial.id)) >= 3
