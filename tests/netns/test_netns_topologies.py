"""Swarm members on separate "hosts": Linux network namespaces joined by veth pairs to a bridge
(its own namespace), so a link can be cut like a robot driving out of Wi-Fi range.

Each member opens its session from a shipped config the way the agent does (see netns_member.py)
and holds the robot's liveliness token. Checked in both topologies: discovery, a cut link drops the
far robot within the 2 s lease (+ margin), healing brings it back, a killed member rejoins.
Needs root and `ip netns`; where namespaces are not permitted the tests skip and say why.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from agent_hosts import require_namespaces

REPO = Path(__file__).resolve().parents[2]
ZENOH_DIR = REPO / "deploy" / "zenoh"
MEMBER = Path(__file__).with_name("netns_member.py")
LEASE_S = 2.0
MARGIN_S = 2.0  # a loaded 2-core box delays callbacks; ZENOH.md measured 1.96 s


def _ip(*args, check=True):
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


class Lan:
    """hosts h1..hN (10.78.x.i/24 on veth vhi) bridged in namespace <tag>br."""

    def __init__(self, n: int):
        self.tag = f"sw{uuid.uuid4().hex[:5]}"
        self.subnet = f"10.{78 + os.getpid() % 50}.{uuid.uuid4().int % 200 + 1}"
        self.bridge_ns = f"{self.tag}br"
        self.hosts = [f"{self.tag}h{i}" for i in range(1, n + 1)]
        _ip("netns", "add", self.bridge_ns)
        _ip("-n", self.bridge_ns, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.bridge_ns, "link", "set", "br0", "up")
        for i, ns in enumerate(self.hosts, 1):
            _ip("netns", "add", ns)
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("link", "add", f"{self.tag}v{i}", "type", "veth", "peer", "name", f"{self.tag}b{i}")
            _ip("link", "set", f"{self.tag}v{i}", "netns", ns, "name", "vh")
            _ip("link", "set", f"{self.tag}b{i}", "netns", self.bridge_ns, "name", f"vb{i}")
            _ip("-n", self.bridge_ns, "link", "set", f"vb{i}", "master", "br0", "up")
            _ip("-n", ns, "addr", "add", f"{self.addr(i)}/24", "dev", "vh")
            _ip("-n", ns, "link", "set", "vh", "up", "multicast", "on")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", "vh")

    def addr(self, i: int) -> str:
        return f"{self.subnet}.{i}"

    def cut(self, i: int):
        _ip("-n", self.bridge_ns, "link", "set", f"vb{i}", "down")

    def heal(self, i: int):
        _ip("-n", self.bridge_ns, "link", "set", f"vb{i}", "up")

    def close(self):
        for ns in [*self.hosts, self.bridge_ns]:
            _ip("netns", "del", ns, check=False)


class Member:
    def __init__(self, ns: str, args: list[str]):
        self.proc = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, str(MEMBER), *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env={**os.environ, "PYTHONPATH": str(REPO)})
        self.log: list[str] = []
        self.cursor = 0  # wait() looks at lines from here on
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self):
        for line in self.proc.stdout:
            self.log.append(line.strip())

    def wait(self, kind: str, key_suffix: str, timeout: float) -> float:
        """Monotonic time (system-wide clock) at which this member saw `kind` for the key, looking
        at lines after the cursor; the cursor then moves past the match."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            while self.cursor < len(self.log):
                parts = self.log[self.cursor].split()
                self.cursor += 1
                if len(parts) >= 3 and parts[0] == kind and parts[1].endswith(key_suffix):
                    return float(parts[2])
            if self.proc.poll() is not None:
                raise AssertionError(f"member exited {self.proc.returncode}: {self.proc.stderr.read()}")
            time.sleep(0.05)
        raise AssertionError(f"no {kind} {key_suffix} within {timeout} s; saw {self.log}")

    def skip_to_now(self):
        self.cursor = len(self.log)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture
def lan():
    require_namespaces()
    net = Lan(3)
    members: list[Member] = []
    net.members = members
    yield net
    for m in members:
        m.stop()
    net.close()


def _config_copy(tmp_path: Path, name: str, replacements: dict[str, str]) -> Path:
    text = (ZENOH_DIR / name).read_text()
    for old, new in replacements.items():
        assert old in text, old
        text = text.replace(old, new)
    out = tmp_path / f"{uuid.uuid4().hex[:6]}-{name}"
    out.write_text(text)
    return out


def _start(lan, i, args) -> Member:
    m = Member(lan.hosts[i - 1], args)
    lan.members.append(m)
    return m


def _cut_heal_kill(lan, members, start_far):
    """The shared scenario: members[0] watches robot r3 (host 3)."""
    near, far = members[0], members[2]
    ready = {}
    for i, m in enumerate(members, 1):
        ready[i] = m.wait("READY", "", 20)
        m.cursor = 0
    near.wait("PUT", "robots/r2", 10)
    near.cursor = 0
    t_r3 = near.wait("PUT", "robots/r3", 10)
    print(f"measure: r1 saw r3's token {t_r3 - max(ready[1], ready[3]):.2f} s after both were up")

    near.skip_to_now()
    t_cut = time.monotonic()
    lan.cut(3)
    t_gone = near.wait("DELETE", "robots/r3", LEASE_S + MARGIN_S + 2)
    lost_after = t_gone - t_cut
    print(f"measure: r3 dropped {lost_after:.2f} s after the cut (lease {LEASE_S} s)")
    assert lost_after <= LEASE_S + MARGIN_S
    # the near robots kept each other through the cut
    assert not any(l.startswith("DELETE") and l.split()[1].endswith("robots/r2") for l in near.log)

    lan.heal(3)
    t_back = near.wait("PUT", "robots/r3", 30)
    print(f"measure: r3 back {t_back - t_gone:.2f} s after the link came up")

    t_killed = time.monotonic()
    far.proc.kill()
    far.proc.wait()
    t_del = near.wait("DELETE", "robots/r3", LEASE_S + MARGIN_S + 2)
    print(f"measure: killed r3 dropped after {t_del - t_killed:.2f} s")
    reborn = start_far()
    t_rejoin = near.wait("PUT", "robots/r3", 30)
    print(f"measure: restarted r3 seen {t_rejoin - t_del:.2f} s after its DELETE")
    reborn.wait("PUT", "robots/r1", 20)  # and it sees the others again


def test_peer_multicast_topology(lan, tmp_path):
    def start(i):
        cfg = _config_copy(tmp_path, "peer-multicast.json5",
                           {'"tcp/0.0.0.0:0"': f'"tcp/{lan.addr(i)}:7447"', '"wlan0"': '"vh"'})
        return _start(lan, i, ["--config", str(cfg), "--mode", "peer", "--robot", f"r{i}", "--interface", "vh"])

    members = [start(i) for i in (1, 2, 3)]
    _cut_heal_kill(lan, members, lambda: start(3))


def test_router_topology(lan, tmp_path):
    # the router runs on host 1 (`swarm router` via its module entry), robots r2/r3 and a watcher r1 are clients
    router_cfg = _config_copy(tmp_path, "router.json5", {"tcp/0.0.0.0:7447": f"tcp/{lan.addr(1)}:7447"})
    router = subprocess.Popen(["ip", "netns", "exec", lan.hosts[0], sys.executable, "-m", "swarmd.cli", "router",
                               "--config", str(router_cfg)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        deadline = time.monotonic() + 20
        line = ""
        while "stop with" not in line and time.monotonic() < deadline:
            line = router.stdout.readline()
            assert line or router.poll() is None, router.stderr.read()
        client_cfg = _config_copy(tmp_path, "client.json5", {"tcp/192.168.50.1:7447": f"tcp/{lan.addr(1)}:7447"})

        def start(i):
            return _start(lan, i, ["--config", str(client_cfg), "--mode", "client", "--robot", f"r{i}"])

        members = [start(i) for i in (1, 2, 3)]
        _cut_heal_kill(lan, members, lambda: start(3))
    finally:
        router.terminate()
        assert router.wait(15) == 0, router.stderr.read()
