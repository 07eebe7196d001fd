"""`swarm sim --mcap FILE` on both engines: the recording's poses are the trajectory's, tick by tick."""

import csv
import json

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from swarmd.cli.main import main


@pytest.mark.parametrize("engine", ["batch", "processes"])
def test_sim_mcap_matches_the_trajectory(tmp_path, engine):
    out, rec = tmp_path / "out", tmp_path / "run.mcap"
    rc = main(["sim", "--engine", engine, "--robots", "3", "--seconds", "3", "--no-gif", "--quiet",
               "--out", str(out), "--mcap", str(rec)])
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mcap"] == str(rec) and summary["engine"] == engine
    rows = list(csv.DictReader(open(out / "trajectory.csv")))
    traj = {(r["robot"], round(float(r["t_s"]), 6)): (float(r["x_m"]), float(r["y_m"])) for r in rows}
    poses = {}
    with open(rec, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages(topics=[f"/robots/r0{i}/pose" for i in range(3)]):
            if channel.topic.endswith("/pose"):
                robot = channel.topic.split("/")[2]
                poses.setdefault(robot, []).append((message.log_time, decoded.pose.position.x, decoded.pose.position.y))
    assert sorted(poses) == ["r00", "r01", "r02"]
    for robot, seq in poses.items():
        assert len(seq) == 30  # one per tick after the first step (ticks 1..30)
        times = [t for t, _x, _y in seq]
        assert times == sorted(times)
        # the pose logged after step k is what the robot observes at tick k: the trajectory's row k
        t0 = times[0]
        for t, x, y in seq[:-1]:
            sim_t = round(0.1 + (t - t0) / 1e9, 6)
            assert traj[(robot, sim_t)] == pytest.approx((x, y), abs=1e-9)
