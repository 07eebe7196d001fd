"""A deployment day, rehearsed (issue 14, item 7): emulated robots on their own network
namespaces, run the way docs/deploy.md says to run real ones.

Three robot laptops (hosts 1-3) run `swarmd` with deploy/robot.example.toml, filled in as an
engineer would: robot id, device ports (pty emulators of one real-time World, in this process) and
the shipped client.json5 pointed at the station's router. So: wind from Zenoh, odometry with no
initial pose, autostart off, the 1 s heartbeat. The station (this namespace, joined to the robot network) runs the router,
`swarm wind`, `swarm pose`, `swarm estop` (the real CLI, as subprocesses) and the hardware
supervisor (a real HardwareRunner and campaign loop, the operator played by this test).

The day: robot02 boots with its gas bridge unplugged (up, degraded, visible) and is plugged in;
the wind comes from `swarm wind`; the poses from a file (`swarm pose --file`); a two-trial hardware
campaign places the robots at each trial's release poses (the operator carries them there) and
runs; in the second trial robot03's link is cut and the operator e-stops the swarm: every robot
stops (robot03 for want of the heartbeat), `swarm estop` names robot03 as not acknowledging, both
results are recorded, and when robot03's link comes back it learns the e-stop from the heartbeat
and stays stopped.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import threading
import time
import tomllib

import pytest

from agent_hosts import REPO, AgentProcess, zenoh_config_copy
from sim.emulators import EmulatedRobot, driver_config, toml_text
from sim.emulators.realtime import RealtimeLoop
from sim.world import World
from swarmd import keys
from swarmd.bus import open_session
from swarmd.messages import DropCounter, receive_sample
from swarmd.supervisor.campaign import execute
from swarmd.supervisor.hardware import HardwareRunner
from swarmd.supervisor.records import CampaignStore
from swarmd.supervisor.spec import spec_from_dict
from swarmd.zenoh_config import ZenohSettings

SWARM = "day"
ROBOTS = ["robot01", "robot02", "robot03"]
HOST_OF = {"robot01": 1, "robot02": 2, "robot03": 3}
BOOT = {"robot01": (6.0, 4.3), "robot02": (6.2, 5.0), "robot03": (5.9, 5.7)}
TIMEOUT_S, MARGIN_S = 1.0, 0.8


def still(em) -> bool:
    return em.roomba.left_mm_s == 0 and em.roomba.right_mm_s == 0


def wait(cond, timeout, what, step=0.02):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(step)
    raise AssertionError(f"{what}: not within {timeout} s")


class Lab:
    """The World behind the emulators, and the operator's hands (carrying robots)."""

    def __init__(self):
        self.world = World({"arena": {"width_m": 12.0, "height_m": 10.0}, "wind": {"speed_mps": 1.0},
                            "plume": {"source_xy": [1.0, 5.0]}}, seed=14)
        for rid, (x, y) in BOOT.items():
            self.world.add_robot(rid, (x, y, math.pi / 2))
        self.ems = {rid: EmulatedRobot(self.world, rid) for rid in self.world.robot_ids}
        self.loop = RealtimeLoop(self.world, self.ems, session=None).start()

    def carry(self, poses: dict) -> None:
        """Lift the robots and put them down at `poses` (their wheels spin a little on the way:
        odometry is garbage until the pose fixes)."""
        self.loop.stop()
        for rid in poses:
            self.world.remove_robot(rid)
        for rid, pose in poses.items():
            self.world.add_robot(rid, pose)
        self.loop = RealtimeLoop(self.world, self.ems, session=None).start()
        time.sleep(0.5)  # the drivers read the encoders' last counts before the fixes are sent

    def close(self) -> None:
        self.loop.stop()
        for em in self.ems.values():
            em.close()


def swarm_cmd(*argv, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "swarmd.cli", *argv], cwd=REPO, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "PYTHONPATH": str(REPO)}, **kw)


def test_a_deployment_day(lan, tmp_path):
    t_day = time.monotonic()
    station = lan.attach_station()
    endpoint = f"tcp/{station}:7447"
    bus = ["--endpoint", endpoint, "--swarm", SWARM]
    router = open_session(ZenohSettings(mode="router", listen=[endpoint], gossip=False, lease_ms=2000))
    drops = DropCounter()
    status, events = {}, []
    subs = [router.declare_subscriber(keys.status_all(SWARM),
                                      lambda s: (m := receive_sample("status", s, drops)) and status.__setitem__(m["robot"], m)),
            router.declare_subscriber(keys.event_all(SWARM),
                                      lambda s: (m := receive_sample("event", s, drops)) and events.append(m))]
    lab = Lab()
    client = zenoh_config_copy(tmp_path, "client.json5", {"tcp/192.168.50.1:7447": endpoint})
    agents: dict[str, AgentProcess] = {}
    wind = None
    try:
        # ---- boot: robot02's gas bridge is unplugged
        lab.ems["robot02"].gas.unplug()
        example_text = (REPO / "deploy" / "robot.example.toml").read_text()
        example = tomllib.loads(example_text)
        assert {"driver", "agent", "law", "control"} <= set(example), (sorted(example), len(example_text))
        for rid in ROBOTS:
            # robot.example.toml as an engineer fills it in: the robot's id, its ports (here the
            # emulators' ptys and their gas channels), the router's client config; no systemd here
            emulated = driver_config(lab.ems[rid])
            driver = {**example["driver"], **{k: emulated[k] for k in ("roomba", "urg", "gas")}}
            assert driver["wind"] == {"source": "zenoh"} and "initial" not in driver["pose"]
            cfg = {**example, "robot_id": rid, "swarm_id": SWARM, "driver": driver,
                   "zenoh": {"config_file": str(client), "mode": "client"},
                   "agent": {**example["agent"], "watchdog": False, "driver_retry_s": 1.0}}
            assert cfg["agent"]["autostart"] is False and cfg["agent"]["heartbeat_timeout_s"] == 1.0
            path = tmp_path / f"{rid}.toml"
            path.write_text(toml_text(cfg))
            agents[rid] = AgentProcess(lan.ns(HOST_OF[rid]), path, tmp_path / f"{rid}.log")
        for a in agents.values():
            a.wait_up(30)
        wait(lambda: set(status) == set(ROBOTS), 10, "every robot's status")
        gas_fault = wait(lambda: next((f for f in status["robot02"]["faults"] if "gas" in f), None), 10,
                         "robot02's gas fault in its status")
        for rid in ("robot01", "robot03"):  # nobody knows where it is, nobody hears wind or heartbeat yet
            wait(lambda: {"no_pose_fix", "stale:wind", "heartbeat_lost"} <= set(status[rid]["faults"]), 10,
                 f"{rid}'s boot faults in its status")
        print(f"measure[boot]: robot02 up degraded with {gas_fault!r}; all three tokens and statuses on the bus")
        lab.ems["robot02"].gas.replug()
        agents["robot02"].wait("fault_cleared", gas_fault, timeout=15, exact=True)

        # ---- the wind station (also the heartbeat), then the poses from a file
        wind = swarm_cmd("wind", "--speed", "1.0", "--dir", "0", *bus)
        assert "1 m/s towards 0 rad" in wind.stderr.readline()
        for rid in ROBOTS:
            agents[rid].wait("fault_cleared", "stale:wind", timeout=10, exact=True)
            agents[rid].wait("fault_cleared", "heartbeat_lost", timeout=10, exact=True)
        poses = tmp_path / "poses.toml"
        true = lab.world.poses()
        poses.write_text("[arena]\nwidth_m = 12.0\nheight_m = 10.0\n\n[poses]\n"
                         + "".join(f"{r} = [{p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}]\n" for r, p in sorted(true.items())))
        p = swarm_cmd("pose", "--file", str(poses), *bus)
        out, err = p.communicate(timeout=30)
        assert p.returncode == 0 and [line.split(":")[0] for line in out.splitlines()] == ROBOTS, err
        for rid in ROBOTS:
            agents[rid].wait("fault_cleared", "no_pose_fix", timeout=5, exact=True)
        wait(lambda: all(status[r]["faults"] == [] for r in ROBOTS), 10, "no faults left")
        print(f"measure[ready]: swarm ready (no faults) {time.monotonic() - t_day:.1f} s into the day")

        # ---- the campaign
        spec = spec_from_dict({
            "name": "rehearsal", "master_seed": 14, "repetitions": 2, "mode": "hardware",
            "arena": {"width_m": 12, "height_m": 10}, "source": {"xy": [1.0, 5.0]},
            "wind": {"speeds_mps": [1.0]},
            "swarm": {"robots": [3], "formations": ["line"], "d1_m": ["law"],
                      "release_region": {"xmin": 5.6, "xmax": 6.6, "ymin": 4.0, "ymax": 6.0}},
            "trial": {"time_limit_s": 3, "max_formation_s": 15, "established": {"hold_s": 1.0}},
            "hardware": {"swarm_id": SWARM, "robot_ids": ROBOTS, "join_timeout_s": 10, "ack_timeout_s": 5,
                         "wind": {"source": "none"}, "zenoh": {"mode": "client", "connect": [endpoint]}},
        })
        prompts: list[str] = []
        estop = {}

        def mid_trial_estop(trial_tag: str) -> None:
            """Once trial 2 runs: cut robot03's link, then e-stop the swarm from the console."""
            wait(lambda: sum(e["kind"] == "start" and e["detail"] == trial_tag for e in events) >= 2, 20, "trial 2 started")
            time.sleep(1.5)
            estop["cut"] = time.monotonic()
            lan.cut(HOST_OF["robot03"])
            proc = swarm_cmd("estop", "--timeout", "3", *bus)
            estop["out"], estop["err"] = proc.communicate(timeout=30)
            estop["code"], estop["done"] = proc.returncode, time.monotonic()
            estop["still"] = [r for r in ROBOTS if still(lab.ems[r])]

        threads = []

        def operator(prompt: str) -> str:
            prompts.append(prompt)
            lab.carry(runner.placement)  # the poses the prompt lists
            if len(prompts) == 2:
                tag = f"{cid}/2"  # the second trial's id, as its start event carries it
                th = threading.Thread(target=mid_trial_estop, args=(tag,), daemon=True)
                th.start()
                threads.append(th)
            return ""

        with CampaignStore(tmp_path / "day.sqlite") as store:
            cid = store.create_campaign(spec)
            runner = HardwareRunner(spec, store, operator=operator)
            try:
                counts = execute(store, cid, runner, progress=False)
            finally:
                runner.close()
            for th in threads:
                th.join(30)
            trials = store.trials(cid)
            outcomes = [store.db.execute("SELECT outcome_json FROM trial WHERE id = ?", (t["id"],)).fetchone()[0]
                        for t in trials]
            estop_events = [(e["robot"], e["kind"]) for e in store.events(trials[1]["id"]) if e["kind"] == "estop"]

        # every result recorded
        assert counts == {"total": 2, "done": 2, "successes": counts["successes"], "interrupted": False, "failed": {}}
        assert all("heading" in p for p in prompts) and len(prompts) == 2
        assert json.loads(outcomes[0])["estopped"] is None and json.loads(outcomes[1])["estopped"]
        assert not trials[1]["success"]
        recorded = json.loads(trials[1]["faults_json"])  # "robot01: estop" (or "... via heartbeat of ...")
        assert all(any(f.startswith(f"{r}: estop") for f in recorded) for r in ("robot01", "robot02")), recorded
        print(f"measure[campaign]: trial 1 established={bool(trials[0]['established'])} "
              f"success={bool(trials[0]['success'])} ({trials[0]['wall_seconds']:.1f} s); trial 2 e-stopped "
              f"after {trials[1]['wall_seconds']:.1f} s")
        # the e-stop: robot03 (cut off) did not acknowledge and is named; the others did
        assert estop["code"] == 1, estop
        assert "robot03: estop NOT ACKNOWLEDGED" in estop["out"] and "from robot03" in estop["err"]
        assert "robot01: estop ok" in estop["out"] and "robot02: estop ok" in estop["out"]
        assert {("robot01", "estop"), ("robot02", "estop")} <= set(estop_events)
        # every robot stopped: robot01/02 by the e-stop, robot03 by the dead-man heartbeat
        assert estop["still"] == ROBOTS, estop
        agents["robot03"].wait("fault", "heartbeat_lost", after=estop["cut"], timeout=1, exact=True)
        t3 = agents["robot03"].find("fault", "heartbeat_lost", after=estop["cut"], exact=True).t
        print(f"measure[estop]: robot03 (cut off) stopped on heartbeat loss {t3 - estop['cut']:.2f} s after the cut; "
              f"swarm estop returned {estop['done'] - estop['cut']:.1f} s after the cut")
        assert t3 - estop["cut"] <= TIMEOUT_S + MARGIN_S

        # robot03 comes back: the heartbeat of `swarm wind` carries the e-stop it missed
        t_heal = time.monotonic()
        lan.heal(HOST_OF["robot03"])
        ev = agents["robot03"].wait("estop", after=t_heal, timeout=20)
        assert ev.detail.startswith("via heartbeat of wind-"), ev.detail
        time.sleep(1.0)
        assert all(still(lab.ems[r]) for r in ROBOTS)
        print(f"measure[heal]: robot03 learnt the e-stop from the heartbeat {ev.t - t_heal:.2f} s after its link "
              f"came back; the whole day took {time.monotonic() - t_day:.0f} s")
        for a in agents.values():
            assert a.alive(), a.tail()
    finally:
        if wind is not None:
            wind.terminate()
            assert wind.wait(10) == 0
        for a in agents.values():
            a.stop()
        lab.close()
        for s in subs:
            s.undeclare()
        router.close()
