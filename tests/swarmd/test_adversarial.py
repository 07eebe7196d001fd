"""Our own adversarial suite: a forger on the bus of a running simulated swarm (real agents, real
Zenoh on loopback) publishes forged states, sequence jumps, ghost robots, token churn, floods of
states and events, forged observations, commands, faults and status. Each run must complete in
bounded time with the right outcome and bounded memory, every refusal counted; where the forged
traffic comes from robots outside the run, the trajectory must be the clean run's, bit for bit."""

import os
import signal
import threading
import time

import msgpack
import pytest
import zenoh

from sim.processes import SimSwarm
from sim.server import MAX_EVENTS_PER_ROBOT
from sim.trial import TrialSetup
from swarmd import keys
from swarmd.messages import pack
from swarmd.zenoh_config import loopback_settings, to_zenoh_config

REGION = (14.6, 15.4, 19.6, 20.4)
#: the cell (swarmd/scope.py, 1 m at 5 m/s) at the middle of REGION: every robot there hears it
CELL = (15, 20)
SECONDS = 12.0


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return 0.0


def _drops(swarm) -> dict:
    out: dict = {}
    for st in swarm.server.status.values():
        for k, v in st["drops"].items():
            out[k] = out.get(k, 0) + v
    for k, v in swarm.server.drops.snapshot().items():
        out[k] = out.get(k, 0) + v
    return out


def _state(robot, seq, tick, x, y):
    return pack("state", {"robot": robot, "seq": seq, "tick": tick, "t": 0.1 * tick, "pose": [x, y, 0.0],
                          "wind": [5.0, 0.0], "gas": 0.0, "detection": False})


class Forger:
    """A plain Zenoh client on the swarm's router, publishing whatever `job(session, world)` does,
    called after every tick of the run (from the launcher's progress callback)."""

    def __init__(self, swarm):
        self.swarm = swarm
        self.session = zenoh.open(to_zenoh_config(loopback_settings("client", connect=[swarm.endpoint])))
        self.sent = 0

    def put(self, key, payload):
        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        self.sent += 1

    def close(self):
        self.session.close()


@pytest.fixture(scope="module")
def swarm():
    with SimSwarm(3, {"wind": {"speed_mps": 5.0}}, seed=1) as s:
        yield s


@pytest.fixture(scope="module")
def clean(swarm):
    return swarm.run_trial(TrialSetup(seed=9, seconds=SECONDS, release_region=REGION))


def _same_trajectory(a, b):
    assert a["trajectory"] == b["trajectory"]
    assert a["final_poses"] == b["final_poses"]


def test_forged_sequence_numbers_cannot_wedge_a_swarm(swarm, clean):
    sid = swarm.swarm_id
    f = Forger(swarm)

    def progress(world):
        if world.tick in (20, 60):  # mid-run: seq = 2**62 for every robot, at the tick about to come
            for r in world.robot_ids:
                x, y = world.poses()[r][:2]
                f.put(keys.state_in_cell(sid, r, CELL), _state(r, 2**62, world.tick, float(x) + 0.05, float(y)))

    t0 = time.monotonic()
    try:
        out = swarm.run_trial(TrialSetup(seed=9, seconds=SECONDS, release_region=REGION), progress=progress)
    finally:
        f.close()
    assert time.monotonic() - t0 < 60
    assert out["ticks"] == clean["ticks"] and out["late_ticks"] == 0
    time.sleep(1.2)  # one more status round
    assert _drops(swarm).get("state:seq_jump", 0) >= 6 * 2  # 3 forged x 2 peers each, twice
    _same_trajectory(out, clean)


def test_ghost_robots_and_token_churn_change_nothing(swarm, clean):
    sid = swarm.swarm_id
    f = Forger(swarm)
    tokens = {}

    def progress(world):
        # ghosts next to the swarm, with this tick's number, and tokens that come and go
        for g in range(5):
            gid = f"ghost{g}"
            x, y = world.poses()[world.robot_ids[g % len(world.robot_ids)]][:2]
            f.put(keys.state_in_cell(sid, gid, CELL), _state(gid, world.tick + 1, world.tick, float(x) + 0.2, float(y) + 0.2))
        gid = f"churn{world.tick % 4}"
        if gid in tokens:
            tokens.pop(gid).undeclare()
        else:
            tokens[gid] = f.session.liveliness().declare_token(keys.liveliness(sid, gid))

    try:
        out = swarm.run_trial(TrialSetup(seed=9, seconds=SECONDS, release_region=REGION), progress=progress)
    finally:
        for t in tokens.values():
            t.undeclare()
        f.close()
    assert f.sent > 100 and out["late_ticks"] == 0 and out["robots"] == 3
    _same_trajectory(out, clean)
    time.sleep(1.2)
    assert _drops(swarm).get("state:not_member", 0) > 0


def test_floods_are_bounded_and_counted(swarm):
    sid = swarm.swarm_id
    pids = [p.pid for p in swarm.procs.values()]
    before = {pid: _rss_mb(pid) for pid in pids}
    stop = threading.Event()
    counts = {"states": 0, "events": 0}

    def flood():
        with zenoh.open(to_zenoh_config(loopback_settings("client", connect=[swarm.endpoint]))) as s:
            n = 0
            while not stop.is_set():
                for _ in range(200):
                    n += 1
                    rid = f"x{n}"  # ever-new robot ids
                    s.put(keys.state_in_cell(sid, rid, CELL), _state(rid, n, 0, 15.0, 20.0))
                    s.put(keys.event(sid, "r01"), pack("event", {"robot": "r01", "t": 0.0, "kind": "detection",
                                                                 "detail": "forged"}))
                counts["states"] += 200
                counts["events"] += 200
                time.sleep(0.01)

    th = threading.Thread(target=flood, daemon=True)
    th.start()
    t0 = time.monotonic()
    try:
        out = swarm.run_trial(TrialSetup(seed=4, seconds=SECONDS, release_region=REGION))
    finally:
        stop.set()
        th.join(10)
    assert time.monotonic() - t0 < 120 and out["robots"] == 3 and not out["lost_robots"]
    assert counts["states"] > 2000
    assert len(swarm.server.events) <= 3 * len(__import__('swarmd.messages').messages.EVENT_KINDS) * MAX_EVENTS_PER_ROBOT
    grown = max(_rss_mb(pid) - before[pid] for pid in pids)
    assert grown < 60, f"an agent grew by {grown:.0f} MB"
    time.sleep(1.2)
    d = _drops(swarm)
    assert d.get("event:flood", 0) > 0 and d.get("state:not_member", 0) > 0, d


def test_forged_faults_status_observations_and_commands(swarm):
    sid = swarm.swarm_id
    f = Forger(swarm)

    def progress(world):
        if world.tick == 5:
            # a forged bad_params fault on a member's key (no trial id of this run) ...
            f.put(keys.event(sid, "r01"), pack("event", {"robot": "r01", "t": 0.0, "kind": "fault",
                                                         "detail": "bad_params: forged"}))
            # ... a status from a robot that is not in the run, claiming 2**62 drops ...
            f.put(keys.status(sid, "intruder"), pack("status", {"robot": "intruder", "t": 0.0, "running": True,
                                                                "estop": False, "overruns": 0, "loops": 0,
                                                                "drops": {"x": 2**62}}))
            # ... a status on another robot's key ...
            f.put(keys.status(sid, "r02"), pack("status", {"robot": "r00", "t": 0.0, "running": True,
                                                           "estop": False, "overruns": 0, "loops": 0,
                                                           "drops": {"x": 2**62}}))
            # ... 200 observations on a robot's sim key, far ahead and behind ...
            for k in range(200):
                obs = msgpack.unpackb(msgpack.packb({"v": 1}))
                obs.update(tick=world.tick + 20 + k if k % 2 else max(0, world.tick - 3), t=0.0,
                           pose=[1.0, 1.0, 0.0], velocity=[0.0, 0.0], wind=[5.0, 0.0], gas=0.0, detection=False,
                           swarm_size=3, faults=[], ranges=b"", angle_min=0.0, angle_step=0.0)
                f.put(keys.sim_obs(sid, "r02"), msgpack.packb(obs))
            # ... and commands for a robot that is not in the run, or on another robot's key
            f.put(keys.sim_cmd(sid, "ghost"), pack("sim_cmd", {"robot": "ghost", "tick": world.tick, "lin": 0.1, "ang": 0.0}))
            f.put(keys.sim_cmd(sid, "r00"), pack("sim_cmd", {"robot": "r01", "tick": world.tick, "lin": 0.1, "ang": 0.0}))

    t0 = time.monotonic()
    try:
        out = swarm.run_trial(TrialSetup(seed=5, seconds=SECONDS, release_region=REGION), progress=progress)
    finally:
        f.close()
    assert time.monotonic() - t0 < 60, "a forged observation made ticks wait"
    assert out["late_ticks"] == 0 and out["robots"] == 3
    assert out["dropped_messages"] < 10_000  # not 2**62
    d = swarm.server.drops.snapshot()
    assert d.get("status:not_member", 0) >= 1 and d.get("status:key_mismatch", 0) >= 1
    assert d.get("sim_cmd:not_member", 0) >= 1 and d.get("sim_cmd:key_mismatch", 0) >= 1
    time.sleep(1.2)
    assert _drops(swarm).get("sim_obs:implausible_tick", 0) >= 50


def test_a_paused_agent_is_waited_for_and_the_run_stays_reproducible(swarm, clean):
    victim = swarm.procs["r01"].pid
    state = {"paused": False}

    def progress(world):
        if world.tick == 30 and not state["paused"]:
            state["paused"] = True
            os.kill(victim, signal.SIGSTOP)
            threading.Timer(1.0, os.kill, (victim, signal.SIGCONT)).start()  # within the 2 s lease

    out = swarm.run_trial(TrialSetup(seed=9, seconds=SECONDS, release_region=REGION), progress=progress)
    assert state["paused"] and out["late_ticks"] == 0 and not out["lost_robots"]
    assert not [e for e in out["events"] if e["kind"] in ("hold", "resume")]
    _same_trajectory(out, clean)


@pytest.mark.parametrize("fault", ["SIGKILL", "SIGSTOP 5 s"])
def test_a_lost_agent_leaves_a_barrier_of_exactly_the_survivors(fault):
    with SimSwarm(3, {"wind": {"speed_mps": 5.0}}, seed=1) as s:
        def progress(world):
            if world.tick == 30:
                if fault == "SIGKILL":
                    s.kill_agent("r02")
                else:  # longer than the 2 s lease: the robot is lost, then wakes up outside the run
                    pid = s.procs["r02"].pid
                    os.kill(pid, signal.SIGSTOP)
                    threading.Timer(5.0, os.kill, (pid, signal.SIGCONT)).start()

        out = s.run_trial(TrialSetup(seed=9, seconds=SECONDS, release_region=REGION), progress=progress)
        assert [x["robot"] for x in out["lost_robots"]] == ["r02"]
        assert out["late_ticks"] == 0
        # survivors keep waiting for each other: no holds, no resumes piling up
        holds = [e for e in out["events"] if e["kind"] in ("hold", "resume")]
        assert len(holds) == 0, holds
