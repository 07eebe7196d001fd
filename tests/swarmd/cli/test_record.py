"""MCAP recordings read back with the mcap reader (protobuf messages decoded with
mcap-protobuf-support): channels, schemas, message counts, timestamps and values agree with what
was published, for `swarm record` on a live swarm and for the writer API a simulator calls per tick."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import time

import pytest
import zenoh
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from swarmd import keys
from swarmd.cli.mcap_log import SwarmRecording
from swarmd.messages import pack
from swarmd.zenoh_config import free_tcp_port

from console_helpers import LiveSim, run_swarm, swarm_cmd

BLOCK = zenoh.CongestionControl.BLOCK


class JsonDecoders(McapDecoderFactory):
    """JSON messages (swarmd.* schemas) decoded as dicts."""

    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


def read_mcap(path):
    """{topic: [(log_time, publish_time, schema name, encoding, decoded message)]}."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), JsonDecoders()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append(
                (message.log_time, message.publish_time, schema.name, channel.message_encoding, decoded))
    return out


def read_summary(path) -> dict[str, tuple[str, int]]:
    """{topic: (schema name, message count)} from the file's summary section."""
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    return {ch.topic: (s.schemas[ch.schema_id].name, s.statistics.channel_message_counts.get(cid, 0))
            for cid, ch in s.channels.items()}


def ts_ns(stamp) -> int:
    return stamp.seconds * 1_000_000_000 + stamp.nanos


def open_client(endpoint: str):
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(cfg)


def test_swarm_record_writes_what_was_published(tmp_path):
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    rcfg = zenoh.Config()
    rcfg.insert_json5("mode", '"router"')
    rcfg.insert_json5("listen/endpoints", json.dumps([endpoint]))
    rcfg.insert_json5("scouting/multicast/enabled", "false")
    router = zenoh.open(rcfg)
    robots = {r: open_client(endpoint) for r in ("ra", "rb")}
    tokens = [s.liveliness().declare_token(keys.liveliness("rec", r)) for r, s in robots.items()]
    out = tmp_path / "run.mcap"
    t_start = time.time_ns()
    proc = subprocess.Popen(swarm_cmd() + ["record", "--endpoint", endpoint, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert "recording swarm rec (2 robots)" in proc.stderr.readline()
        # wait until the recorder's subscriptions have reached every publisher (a busy machine is slow)
        for r, s in robots.items():
            for key in (keys.state("rec", r), keys.event("rec", r), keys.status("rec", r), keys.wind("rec")):
                pub = s.declare_publisher(key)
                deadline = time.monotonic() + 15
                while not pub.matching_status.matching and time.monotonic() < deadline:
                    time.sleep(0.02)
                assert pub.matching_status.matching, key
                pub.undeclare()
        K = 20
        published: dict[str, list[dict]] = {r: [] for r in robots}
        t_first = time.time_ns()
        for k in range(K):
            for i, (r, s) in enumerate(robots.items()):
                st = {"robot": r, "seq": k + 1, "tick": k, "t": 0.1 * k, "pose": [1.0 + 0.01 * k, 2.0 * i, 0.1 * k],
                      "wind": [1.0, 0.1 * i], "gas": 0.001 * k, "detection": k >= 15}
                published[r].append(st)
                s.put(keys.state("rec", r), pack("state", st), congestion_control=BLOCK)
            time.sleep(0.01)
        for r, s in robots.items():
            for kind, detail in (("detection", "gas=0.02"), ("fault", "bump"), ("fault_cleared", "bump")):
                s.put(keys.event("rec", r), pack("event", {"robot": r, "t": 2.0, "kind": kind, "detail": detail}),
                      congestion_control=BLOCK)
            for n in range(2):
                s.put(keys.status("rec", r), pack("status", {"robot": r, "t": 1.0 + n, "running": True, "estop": False,
                                                             "overruns": 0, "loops": 10 * n, "drops": {}}),
                      congestion_control=BLOCK)
        sup = robots["ra"]
        for w in ([2.0, 0.0], [2.0, 0.5]):
            sup.put(keys.wind("rec"), pack("wind", {"t": 3.0, "wind": w}), congestion_control=BLOCK)
        for _ in range(5):  # malformed: counted and skipped
            sup.put(keys.state("rec", "ra"), b"\xc1garbage", congestion_control=BLOCK)
        for _ in range(2):  # rb's state on ra's key
            sup.put(keys.state("rec", "ra"), pack("state", published["rb"][0]), congestion_control=BLOCK)
        t_last = time.time_ns()
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
        for t in tokens:
            t.undeclare()
        for s in robots.values():
            s.close()
        router.close()
    assert proc.returncode == 0, err
    assert "skipped 7 malformed messages: state:key_mismatch=2, state:not_msgpack=5" in err

    summary = read_summary(out)
    expected = {"/tf": ("foxglove.FrameTransforms", 2 * K), "/scene": ("foxglove.SceneUpdate", 2 * K),
                "/events": ("foxglove.Log", 2 * 3 + 2), "/swarm/wind": ("swarmd.WindReading", 2)}
    for r in robots:
        expected.update({f"/robots/{r}/pose": ("foxglove.PoseInFrame", K), f"/robots/{r}/gas": ("swarmd.GasReading", K),
                         f"/robots/{r}/wind": ("swarmd.WindReading", K), f"/robots/{r}/status": ("swarmd.Status", 2)})
    assert summary == expected

    msgs = read_mcap(out)
    for topic, items in msgs.items():
        times = [lt for lt, _, _, _, _ in items]
        lowest = t_start if topic == "/events" else t_first  # "online" comes when the recorder starts
        assert times == sorted(times) and all(lowest <= t <= t_last + 2_000_000_000 for t in times), topic
        assert all(lt == pt for lt, pt, _, _, _ in items)  # log time = publish time = receipt
        assert {enc for _, _, _, enc, _ in items} == {"json" if summary[topic][0].startswith("swarmd.") else "protobuf"}
    for r in robots:
        poses = [m for *_, m in msgs[f"/robots/{r}/pose"]]
        for st, (lt, _, _, _, m) in zip(published[r], msgs[f"/robots/{r}/pose"]):
            assert m.frame_id == "world" and ts_ns(m.timestamp) == lt
            assert (m.pose.position.x, m.pose.position.y) == (st["pose"][0], st["pose"][1])
            assert 2 * math.atan2(m.pose.orientation.z, m.pose.orientation.w) == pytest.approx(st["pose"][2])
        assert len(poses) == K
        gas = [m for *_, m in msgs[f"/robots/{r}/gas"]]
        assert [(g["t"], g["gas"], g["detection"]) for g in gas] == [(s["t"], s["gas"], s["detection"]) for s in published[r]]
    logs = [m for *_, m in msgs["/events"]]
    assert sorted((m.name, m.message) for m in logs if m.message not in ("online",)) == sorted(
        (r, f"{k}: {d}") for r in robots for k, d in (("detection", "gas=0.02"), ("fault", "bump"), ("fault_cleared", "bump")))
    assert sorted(m.name for m in logs if m.message == "online") == ["ra", "rb"]


def test_the_sim_writer_api_agrees_with_the_run_trajectory(tmp_path):
    """What `swarm sim --mcap` does: the writer called per tick of a lockstep run of real agents."""
    from sim.processes import SimSwarm
    from sim.trial import TrialSetup

    path = tmp_path / "sim.mcap"
    epoch = 1_800_000_000.0
    with SimSwarm(2, {"wind": {"speed_mps": 1.0}}, seed=4) as swarm, SwarmRecording(path, epoch_s=epoch) as rec:
        outcome = swarm.run_trial(TrialSetup(seed=4, seconds=3.0),
                                  progress=lambda w: rec.log_world(w, events=swarm.server.events))
        events = list(swarm.server.events)
        beams = swarm.world_config().laser.beams
    ticks, ids = outcome["ticks"], outcome["robot_ids"]
    summary = read_summary(path)
    for r in ids:
        assert summary[f"/robots/{r}/pose"] == ("foxglove.PoseInFrame", ticks)
        assert summary[f"/robots/{r}/scan"] == ("foxglove.LaserScan", ticks)
        assert summary[f"/robots/{r}/gas"] == ("swarmd.GasReading", ticks)
        assert summary[f"/robots/{r}/wind"] == ("swarmd.WindReading", ticks)
    assert summary["/scene"] == ("foxglove.SceneUpdate", ticks)
    assert summary["/events"] == ("foxglove.Log", len(events)) and len(events) >= 2  # resets at least

    # the trajectory holds the observation of ticks 0..K-1; the writer logs each after its step (1..K)
    rows = {(r, round(t, 6)): (x, y, th, gas, det) for _tick, t, r, x, y, th, _v, _w, gas, det in outcome["trajectory"]}
    msgs = read_mcap(path)
    matched = 0
    for r in ids:
        gas_msgs = msgs[f"/robots/{r}/gas"]
        for (lt, _, _, _, m), (glt, _, _, _, g) in zip(msgs[f"/robots/{r}/pose"], gas_msgs):
            t = lt / 1e9 - epoch
            assert lt == glt == ts_ns(m.timestamp) == round((epoch + t) * 1e9)
            row = rows.get((r, round(g["t"], 6)))
            if row is None:
                continue  # the last tick (its observation is sent after the trial ended)
            matched += 1
            assert (m.pose.position.x, m.pose.position.y) == (row[0], row[1])
            assert (g["gas"], int(g["detection"])) == (row[3], row[4])
        for *_, scan in msgs[f"/robots/{r}/scan"]:
            assert scan.frame_id == r and len(scan.ranges) == beams
    assert matched == len(ids) * (ticks - 1)
    assert sorted((m.name, m.message) for *_, m in msgs["/events"]) == sorted(
        (e["robot"], f"{e['kind']}: {e['detail']}" if e["detail"] else e["kind"]) for e in events)


def test_swarm_record_on_real_agents_has_every_robots_channels(tmp_path):
    with LiveSim(3) as sim:
        out = tmp_path / "live.mcap"
        proc = run_swarm("record", "--endpoint", sim.endpoint, "--out", str(out), "--seconds", "2")
        assert proc.returncode == 0, proc.stderr
        again = run_swarm("record", "--endpoint", sim.endpoint, "--out", str(out), "--seconds", "1")
        assert again.returncode == 2 and again.stderr.count("\n") == 1 and "exists already" in again.stderr
    summary = read_summary(out)
    for r in sim.robot_ids:
        for what in ("pose", "scan", "gas", "wind", "status"):
            assert summary[f"/robots/{r}/{what}"][1] >= 1, (r, what)
        # one state per tick, one scan per observation: 2 s at 25 ticks/s
        assert summary[f"/robots/{r}/pose"][1] >= 20
        assert abs(summary[f"/robots/{r}/pose"][1] - summary[f"/robots/{r}/scan"][1]) <= 5


def test_record_bad_output_and_unknown_swarm_are_one_line(tmp_path):
    proc = run_swarm("record", "--out", str(tmp_path / "nodir" / "x.mcap"), "--endpoint",
                     f"tcp/127.0.0.1:{free_tcp_port()}", "--timeout", "1")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1  # the endpoint fails first, in 1 s
    with pytest.raises(Exception) as exc:
        SwarmRecording(tmp_path / "nodir" / "x.mcap")
    assert "--out" in str(exc.value)
