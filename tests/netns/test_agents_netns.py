"""Fault tests across hosts with real `swarmd` agents (issue 6, item 5).

Three "robot laptops" are network namespaces on a veth bridge (agent_hosts.RobotLan): r00 on
host 1, r01 on host 2, r02 and r03 on host 3 (two robots, so the far host is not a lone robot that
just holds). Every agent is `python -m swarmd.cli.agent_main` on the real hardware driver (Roomba OI,
URG SCIP 2.0, gas bridge) talking to pty emulators of one sim World stepped in real time in the
test process; the pty paths are files, so the agents reach them from inside their namespaces.
Wind is fixed in each agent's config (1 m/s along +x): no wind traffic crosses the cut link.
Zenoh comes from the shipped deploy/zenoh configs with the test's addresses put in.

Router topology (clients around `swarm router` on host 1), in full: discovery, the cross-wind line
forms, cutting host 3's link makes the near robots report r02/r03 peer_lost within the lease
while keeping their own line, healing brings peer_joined and the line back, and an agent killed
with SIGKILL is reported lost and rejoins once restarted. Peer topology (multicast scouting pinned
to the veth): discovery, cut (the far pair keeps each other on its host), heal.

"Dropped from the table" is the agent's first peer_lost for the robot: its state timeout
(agent.peer_timeout_s, 1.5 s) or the withdrawal of its liveliness token (lease 2 s), whichever
comes first. In peer mode Zenoh does not always withdraw the tokens of two peers cut off together
(partition_token_probe.py shows it with bare sessions), so there only the table drop is required
and the missing withdrawals are counted. Late states between robots that are still linked (a
loaded machine stalls the agents' loops) are counted, not failed; a lost token between them fails.
Timings are printed (`pytest -s`). Without permission to create namespaces the tests skip and say why.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agent_hosts import REPO, AgentProcess, RobotLan, tcp_links, zenoh_config_copy
from sim.emulators import EmulatedRobot, driver_config, toml_text
from sim.emulators.realtime import RealtimeLoop
from sim.world import World
from swarmd.control import formation_error
from swarmd.law import EQ9

SWARM = "nsx"
WIND_MPS = 1.0
WIND_DIR = np.array([1.0, 0.0])
D1 = float(EQ9.d1(WIND_MPS))  # 0.719 m
LEASE_S = 2.0
MARGIN_S = 2.0  # callbacks on a loaded 2-core box run late (the bare-session netns tests use the same)
#: bunched cross-wind (0.45 m apart, D1 is 0.72 m) and a little staggered along the wind
RELEASE = {"r00": (6.0, 4.3), "r01": (6.15, 4.75), "r02": (5.9, 5.2), "r03": (6.05, 5.65)}
HOST_OF = {"r00": 1, "r01": 2, "r02": 3, "r03": 3}
FAR_HOST = 3
NEAR = [r for r, h in HOST_OF.items() if h != FAR_HOST]
FAR = [r for r, h in HOST_OF.items() if h == FAR_HOST]


def is_line(m: dict) -> bool:
    return m["along_wind_spread_m"] <= 0.5 * D1 and m["gap_max_rel_error"] <= 0.3


class EmulatedSwarm:
    """The world and its device emulators (root namespace) plus the agents on the LAN's hosts."""

    def __init__(self, lan: RobotLan, workdir: Path, zenoh_table):
        self.lan = lan
        self.workdir = workdir
        self.zenoh_table = zenoh_table  # robot id -> the agent's [zenoh] table
        self.world = World({"arena": {"width_m": 12.0, "height_m": 10.0}, "wind": {"speed_mps": WIND_MPS},
                            "plume": {"source_xy": [1.0, 5.0]}}, seed=2)
        for rid, (x, y) in RELEASE.items():
            self.world.add_robot(rid, (x, y, math.pi / 2))
        self.ems = {rid: EmulatedRobot(self.world, rid) for rid in self.world.robot_ids}
        self.loop = RealtimeLoop(self.world, self.ems, session=None).start()
        self.agents: dict[str, AgentProcess] = {}
        self.retired: list[AgentProcess] = []

    def start_agent(self, rid: str, pose=None) -> AgentProcess:
        """Launch rid's agent on its host; `pose` (a restart) re-initialises its odometry there."""
        driver = driver_config(self.ems[rid])
        driver["wind"] = {"source": "fixed", "speed_mps": WIND_MPS, "direction_rad": 0.0}
        if pose is not None:
            driver["pose"]["initial"] = [float(v) for v in pose]
        cfg = {"robot_id": rid, "swarm_id": SWARM, "driver": driver, "law": {"name": "eq9"},
               "zenoh": self.zenoh_table(rid),
               # no heartbeat here (its behaviour across namespaces is tests/netns/test_heartbeat_netns.py)
               "agent": {"autostart": True, "watchdog": False, "heartbeat_timeout_s": 0}}
        path = self.workdir / f"{rid}-{len(self.retired)}.toml"
        path.write_text(toml_text(cfg))
        if rid in self.agents:
            self.retired.append(self.agents.pop(rid))
        agent = AgentProcess(self.lan.ns(HOST_OF[rid]), path, self.workdir / f"{rid}.log")
        self.agents[rid] = agent
        return agent

    def positions(self, rids) -> np.ndarray:
        poses = self.world.poses()
        return np.array([poses[r][:2] for r in rids])

    def metrics(self, rids) -> dict:
        return formation_error(self.positions(rids), WIND_DIR, D1)

    def wait_line(self, rids, timeout: float, hold_s: float = 2.0) -> tuple[float, dict]:
        """Seconds until `rids` formed a line that then held for hold_s, and its metrics."""
        t0 = time.monotonic()
        held = None
        m = self.metrics(rids)
        while time.monotonic() - t0 < timeout:
            self.assert_running()
            m = self.metrics(rids)
            if is_line(m):
                held = held or time.monotonic()
                if time.monotonic() - held >= hold_s:
                    return held - t0, m
            else:
                held = None
            time.sleep(0.1)
        raise AssertionError(f"{rids}: no line held {hold_s} s within {timeout} s; now {m}\n"
                             + self.agents[rids[0]].tail())

    def assert_running(self) -> None:
        for rid, a in self.agents.items():
            assert a.alive(), f"agent {rid} exited {a.proc.returncode}:\n{a.tail()}"

    def discovery(self, timeout: float = 30.0) -> tuple[float, float]:
        """Wait until every agent reported peer_joined for every other. Returns the seconds from
        the last agent's launch, and from its "up" log line (token declared), to the full mesh."""
        ups = [a.wait_up(timeout) for a in self.agents.values()]
        last = 0.0
        for rid, a in self.agents.items():
            for other in self.agents:
                if other != rid:
                    last = max(last, a.wait("peer_joined", other, timeout=timeout).t)
        return last - max(a.started for a in self.agents.values()), last - max(ups)

    def close(self) -> None:
        for a in [*self.agents.values(), *self.retired]:
            a.stop()
        self.loop.stop()
        for em in self.ems.values():
            em.close()


def _router(lan: RobotLan, tmp_path: Path) -> subprocess.Popen:
    """`swarm router` (its module entry) on host 1 from the shipped router.json5."""
    cfg = zenoh_config_copy(tmp_path, "router.json5", {"tcp/0.0.0.0:7447": f"tcp/{lan.addr(1)}:7447"})
    proc = subprocess.Popen(["ip", "netns", "exec", lan.ns(1), sys.executable, "-m", "swarmd.cli", "router",
                             "--config", str(cfg)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)})
    deadline = time.monotonic() + 20
    line = ""
    while "stop with" not in line:
        line = proc.stdout.readline()
        if (not line and proc.poll() is not None) or time.monotonic() > deadline:
            proc.kill()
            raise AssertionError(f"router did not start: {proc.stderr.read()}")
    return proc


def _cut_timings(swarm: EmulatedSwarm, t_cut: float, sample=None) -> dict:
    """Watch the near agents after the far host's link was cut, for the lease + margin (+1 s)
    or until every far token is withdrawn everywhere. For each (near, far) pair: seconds from the
    cut to the first peer_lost (state timeout "r02 (timeout)" or token, whichever came first: the
    robot is out of the table) and to the token's peer_lost (None when it never came)."""
    deadline = t_cut + LEASE_S + MARGIN_S + 1.0
    while time.monotonic() < deadline:
        if sample is not None:
            sample()
        if all(swarm.agents[n].find("peer_lost", f, after=t_cut, exact=True) for n in NEAR for f in FAR):
            break
        time.sleep(0.1)
    out = {}
    for near in NEAR:
        a = swarm.agents[near]
        for far in FAR:
            first = a.find("peer_lost", far, after=t_cut)
            token = a.find("peer_lost", far, after=t_cut, exact=True)
            out[(near, far)] = (first and first.t - t_cut, token and token.t - t_cut, first and first.detail)
    return out


def _report_cut(label: str, lost: dict) -> None:
    for (near, far), (first, token, detail) in sorted(lost.items()):
        first_s = "never" if first is None else f"{first:.2f} s after the cut ('{detail}')"
        token_s = "never" if token is None else f"{token:.2f} s"
        print(f"measure[{label}]: {near} dropped {far} {first_s}, its token withdrawn: {token_s} (lease {LEASE_S} s)")


def _same_side_losses(swarm: EmulatedSwarm, group: list[str], since: float) -> tuple[list, list]:
    """Within a group still connected: (token losses, state timeouts) among its robots since `since`.
    A token loss means the link between them broke; a state timeout alone is a late state (a
    loaded machine stalls the agents' loops), reported but not a link fault."""
    tokens, timeouts = [], []
    for r in group:
        for e in swarm.agents[r].events:
            if e.t > since and e.kind == "peer_lost" and e.detail.split()[0] in group:
                (timeouts if e.detail.endswith("(timeout)") else tokens).append((r, e.detail))
    return tokens, timeouts


def test_router_topology_agents(lan, tmp_path):
    router = _router(lan, tmp_path)
    client = zenoh_config_copy(tmp_path, "client.json5", {"tcp/192.168.50.1:7447": f"tcp/{lan.addr(1)}:7447"})
    swarm = EmulatedSwarm(lan, tmp_path, lambda rid: {"config_file": str(client)})
    try:
        start = swarm.metrics(list(RELEASE))
        assert not is_line(start)  # bunched: gaps 0.45 m against D1 0.72 m
        for rid in RELEASE:
            swarm.start_agent(rid)
        from_launch, from_up = swarm.discovery()
        print(f"measure[router]: full mesh (each agent logged peer_joined for the 3 others) {from_launch:.2f} s "
              f"after the last agent was launched, {from_up:+.2f} s after it was up")

        t_line, m = swarm.wait_line(list(RELEASE), timeout=60)
        print(f"measure[router]: line of 4 formed {t_line:.1f} s after the full mesh (error {start['error']:.2f} -> {m['error']:.2f}, "
              f"gaps {m['gap_min_m']:.2f}..{m['gap_max_m']:.2f} m, D1 {D1:.3f} m)")

        # ---- cut the far host: its robots leave the near robots' tables within the lease
        worst_near = {"gap_max_rel_error": 0.0, "along_wind_spread_m": 0.0}

        def sample_near():
            m = swarm.metrics(NEAR)
            for k in worst_near:
                worst_near[k] = max(worst_near[k], m[k])

        t_cut = time.monotonic()
        lan.cut(FAR_HOST)
        lost = _cut_timings(swarm, t_cut, sample_near)
        _report_cut("router", lost)
        for pair, (first, token, _) in lost.items():  # through the router, the token goes reliably
            assert first is not None and token is not None and token <= LEASE_S + MARGIN_S, (pair, lost)
        for far in FAR:  # the far host lost the router: its robots hold position
            swarm.agents[far].wait("hold", after=t_cut, timeout=LEASE_S + MARGIN_S)
        # the near robots keep each other and their line for a while longer
        t_watch = time.monotonic()
        while time.monotonic() - t_watch < 3.0:
            sample_near()
            time.sleep(0.1)
        tokens, timeouts = _same_side_losses(swarm, NEAR, t_cut)
        assert not tokens, f"the near robots lost each other through the cut: {tokens}"
        print(f"measure[router]: near pair during the cut: worst gap error {worst_near['gap_max_rel_error']:.1%}, "
              f"worst along-wind spread {worst_near['along_wind_spread_m']:.3f} m; late-state timeouts between "
              f"them: {len(timeouts)}")
        assert worst_near["gap_max_rel_error"] <= 0.3 and worst_near["along_wind_spread_m"] <= 0.5 * D1

        # ---- heal: everyone back, one line again
        at_heal = swarm.metrics(list(RELEASE))
        t_heal = time.monotonic()
        lan.heal(FAR_HOST)
        back = max(swarm.agents[n].wait("peer_joined", f, after=t_heal, timeout=30).t for n in NEAR for f in FAR)
        back_far = max(swarm.agents[f].wait("peer_joined", n, after=t_heal, timeout=30).t for n in NEAR for f in FAR)
        print(f"measure[router]: after the heal the near robots saw r02/r03 again in {back - t_heal:.2f} s, "
              f"the far robots saw r00/r01 in {back_far - t_heal:.2f} s")
        for far in FAR:
            swarm.agents[far].wait("resume", after=t_heal, timeout=10)
        t_reform, m = swarm.wait_line(list(RELEASE), timeout=30)
        print(f"measure[router]: one line of 4 (held 2 s) from {time.monotonic() - 2.0 - t_heal:.1f} s after the heal, "
              f"gap error {m['gap_max_rel_error']:.1%} (at the heal: {at_heal['gap_max_rel_error']:.1%}; "
              f"the far pair held position while cut off)")

        # ---- SIGKILL one agent (alone on host 2), restart it where its robot now is
        victim = "r01"
        before = swarm.positions([victim])[0]
        t_kill = swarm.agents[victim].kill()
        peers = [r for r in RELEASE if r != victim]
        gone = max(swarm.agents[p].wait("peer_lost", victim, after=t_kill, timeout=LEASE_S + MARGIN_S + 1).t
                   for p in peers)
        print(f"measure[router]: SIGKILLed {victim} dropped by all peers {gone - t_kill:.2f} s after the kill")
        assert gone - t_kill <= LEASE_S + MARGIN_S
        pose = swarm.world.poses()[victim]
        drift = float(np.hypot(*(np.asarray(pose[:2]) - before)))
        t_restart = time.monotonic()
        reborn = swarm.start_agent(victim, pose=pose)
        t_up = reborn.wait_up()
        rejoined = max(swarm.agents[p].wait("peer_joined", victim, after=t_restart, timeout=30).t for p in peers)
        sees = max(reborn.wait("peer_joined", p, timeout=30).t for p in peers)
        print(f"measure[router]: restarted {victim}: up {t_up - t_restart:.2f} s after launch (interpreter start "
              f"and device handshakes), seen by all peers {rejoined - t_restart:.2f} s and saw them all "
              f"{sees - t_restart:.2f} s after launch; its base drifted {drift:.3f} m while no agent drove it")
        t_reform, m = swarm.wait_line(list(RELEASE), timeout=30)
        print(f"measure[router]: line of 4 after the restart (gap error {m['gap_max_rel_error']:.1%}), "
              f"{time.monotonic() - t_up:.1f} s after {victim} was up")
        assert swarm.ems[victim].roomba.commands_seen.count("START") >= 2  # the new agent took the base over
    finally:
        swarm.close()
        router.terminate()
        assert router.wait(15) == 0, router.stderr.read()


def test_peer_multicast_topology_agents(lan, tmp_path):
    if shutil.which("ss") is None:
        pytest.fail("the ss command (iproute2) is not installed: cannot see the peers' direct links")
    port = {"r00": 7447, "r01": 7447, "r02": 7447, "r03": 7448}  # r02 and r03 share host 3
    listen = {rid: f"{lan.addr(HOST_OF[rid])}:{port[rid]}" for rid in RELEASE}

    def zenoh_table(rid):
        cfg = zenoh_config_copy(tmp_path, "peer-multicast.json5", {
            '"tcp/0.0.0.0:0"': f'"tcp/{listen[rid]}"', '"wlan0"': '"vh"'})
        return {"config_file": str(cfg)}

    swarm = EmulatedSwarm(lan, tmp_path, zenoh_table)
    try:
        for rid in RELEASE:
            swarm.start_agent(rid)
        from_launch, from_up = swarm.discovery()
        print(f"measure[peer]: every agent logged peer_joined for the 3 others {from_launch:.2f} s "
              f"after the last agent was launched ({from_up:+.2f} s after it was up)")
        # A token can arrive brokered through a third peer before the two have their own link;
        # the scenario starts once the mesh of direct links (6 for 4 robots) is complete.
        want = {tuple(sorted((a, b))) for a in RELEASE for b in RELEASE if a < b}
        t_launch = max(a.started for a in swarm.agents.values())
        deadline = time.monotonic() + 30
        while (have := tcp_links(lan, swarm.agents, listen)) != want:
            assert time.monotonic() < deadline, f"direct links after 30 s: {sorted(have)}"
            swarm.assert_running()
            time.sleep(0.2)
        print(f"measure[peer]: full mesh of direct TCP links {time.monotonic() - t_launch:.2f} s after the last "
              f"agent was launched")

        t_cut = time.monotonic()
        lan.cut(FAR_HOST)
        lost = _cut_timings(swarm, t_cut)
        _report_cut("peer", lost)
        for pair, (first, _, _) in lost.items():
            assert first is not None and first <= LEASE_S + MARGIN_S, (pair, lost)
        stale = sorted(pair for pair, (_, token, _) in lost.items() if token is None)
        # Zenoh 1.x peer mode keeps some tokens of peers partitioned away together (seen with bare
        # sessions too); the agents' state timeout is what takes those robots out of the table.
        print(f"measure[peer]: far tokens never withdrawn at the near robots: {len(stale)} of {len(lost)} {stale}")
        time.sleep(1.0)
        # peer-to-peer: the near robots keep their direct link, and so do the two on the far host
        for group in (NEAR, FAR):
            tokens, timeouts = _same_side_losses(swarm, group, t_cut)
            assert not tokens, f"{group} lost each other through the cut: {tokens}"
            print(f"measure[peer]: {'+'.join(group)} kept their link through the cut (late-state timeouts: "
                  f"{len(timeouts)})")

        t_heal = time.monotonic()
        lan.heal(FAR_HOST)
        deadline = time.monotonic() + 30
        while (have := tcp_links(lan, swarm.agents, listen)) != want:
            assert time.monotonic() < deadline, f"direct links 30 s after the heal: {sorted(have)}"
            time.sleep(0.2)
        relinked = time.monotonic() - t_heal
        back = [swarm.agents[n].wait("peer_joined", f, after=t_heal, timeout=30).t - t_heal
                for (n, f), (_, token, _) in lost.items() if token is not None]
        print(f"measure[peer]: after the heal: direct links re-formed in {relinked:.2f} s; withdrawn far tokens "
              f"back (peer_joined) within {max(back, default=0.0):.2f} s")
        swarm.assert_running()
    finally:
        swarm.close()
