"""Helpers for running real `swarmd` agents on separate "robot laptops" (network namespaces).

`RobotLan` builds host namespaces joined by veth pairs to a bridge living in a namespace of its
own, so cutting a host's link is `ip link set vbN down` on the bridge side, the way a robot drives
out of Wi-Fi range: the host keeps its address and its local links, it just hears nobody.
`AgentProcess` runs `python -m swarmd.cli.agent_main` inside a namespace and stamps every log line
with the (system-wide) monotonic clock when it arrives, so the test can time peer_lost/peer_joined.
Nothing is left behind: every process is stopped and every namespace (with its veth ends) deleted.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ZENOH_DIR = REPO / "deploy" / "zenoh"

#: the agent's log format is "%(asctime)s %(name)s %(levelname)s %(message)s"
_EVENT = re.compile(r" swarmd\.agent INFO event (\S+) ?(.*)$")
_UP = re.compile(r" swarmd\.agent (?:INFO|WARNING) agent \S+ up ")  # WARNING: up, degraded


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


def namespaces_unavailable() -> str | None:
    """None when this process may create network namespaces, else why not."""
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed"
    probe = f"swap{uuid.uuid4().hex[:6]}"
    proc = _ip("netns", "add", probe, check=False)
    if proc.returncode != 0:
        return f"'ip netns add' is not permitted here: {proc.stderr.strip() or proc.returncode}"
    _ip("netns", "del", probe, check=False)
    return None


def require_namespaces() -> None:
    """Fail the calling test, naming the reason, when this process cannot create network
    namespaces. These tests are part of the suite (CI runs it as root on Linux); they never skip:
    a whole-system test that silently does not run proves nothing."""
    import pytest

    reason = namespaces_unavailable()
    if reason:
        pytest.fail(f"network namespaces unavailable: {reason} (run the suite as root on Linux)")


class RobotLan:
    """Hosts 1..n, each a namespace with interface `vh` at <subnet>.<i>/24, bridged on br0."""

    def __init__(self, n_hosts: int):
        self.tag = f"sa{uuid.uuid4().hex[:5]}"
        self.subnet = f"10.{130 + os.getpid() % 60}.{uuid.uuid4().int % 250 + 1}"
        self.bridge_ns = f"{self.tag}br"
        self.hosts: list[str] = []
        try:
            _ip("netns", "add", self.bridge_ns)
            _ip("-n", self.bridge_ns, "link", "add", "br0", "type", "bridge")
            _ip("-n", self.bridge_ns, "link", "set", "br0", "up")
            for i in range(1, n_hosts + 1):
                self._add_host(i)
        except BaseException:
            self.close()
            raise

    def _add_host(self, i: int) -> None:
        ns = f"{self.tag}h{i}"
        _ip("netns", "add", ns)
        self.hosts.append(ns)
        _ip("-n", ns, "link", "set", "lo", "up")
        host_end, bridge_end = f"{self.tag}v{i}", f"{self.tag}b{i}"
        _ip("link", "add", host_end, "type", "veth", "peer", "name", bridge_end)
        _ip("link", "set", host_end, "netns", ns, "name", "vh")
        _ip("link", "set", bridge_end, "netns", self.bridge_ns, "name", f"vb{i}")
        _ip("-n", self.bridge_ns, "link", "set", f"vb{i}", "master", "br0", "up")
        _ip("-n", ns, "addr", "add", f"{self.addr(i)}/24", "dev", "vh")
        _ip("-n", ns, "link", "set", "vh", "up", "multicast", "on")
        _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", "vh")  # multicast scouting goes out on vh

    def attach_station(self) -> str:
        """Join this (root) namespace to the bridge at <subnet>.200, as the operator's laptop on
        the robot network; returns its address. Its veth goes with close() (tagged name)."""
        root_end = f"{self.tag}vs"
        _ip("link", "add", root_end, "type", "veth", "peer", "name", f"{self.tag}bs")
        _ip("link", "set", f"{self.tag}bs", "netns", self.bridge_ns, "name", "vbs")
        _ip("-n", self.bridge_ns, "link", "set", "vbs", "master", "br0", "up")
        _ip("addr", "add", f"{self.subnet}.200/24", "dev", root_end)
        _ip("link", "set", root_end, "up")
        return f"{self.subnet}.200"

    def ns(self, i: int) -> str:
        return self.hosts[i - 1]

    def addr(self, i: int) -> str:
        return f"{self.subnet}.{i}"

    def cut(self, i: int) -> None:
        _ip("-n", self.bridge_ns, "link", "set", f"vb{i}", "down")

    def heal(self, i: int) -> None:
        _ip("-n", self.bridge_ns, "link", "set", f"vb{i}", "up")

    def close(self) -> None:
        """Delete the namespaces (their veth ends go with them) and any veth end a failed
        setup left in the root namespace."""
        for ns in [*self.hosts, self.bridge_ns]:
            _ip("netns", "del", ns, check=False)
        self.hosts = []
        for link in self._root_links():
            _ip("link", "del", link, check=False)

    def _root_links(self) -> list[str]:
        out = _ip("-o", "link", "show", check=False).stdout.splitlines()
        names = [line.split(":")[1].strip().split("@")[0] for line in out if line.count(":") >= 2]
        return [n for n in names if n.startswith(self.tag)]

    def leftovers(self) -> list[str]:
        """Namespaces and root-namespace links of this LAN still present (cleanup assertion)."""
        listed = _ip("netns", "list", check=False).stdout.split()
        return [name for name in listed if name.startswith(self.tag)] + self._root_links()


def zenoh_config_copy(out_dir: Path, name: str, replacements: dict[str, str]) -> Path:
    """A shipped deploy/zenoh config with the test's addresses put in (each must be present)."""
    text = (ZENOH_DIR / name).read_text()
    for old, new in replacements.items():
        if old not in text:
            raise AssertionError(f"{name} no longer contains {old!r}")
        text = text.replace(old, new)
    out = out_dir / f"{uuid.uuid4().hex[:6]}-{name}"
    out.write_text(text)
    return out


try:  # resolved once here: the forked child should only make the call
    _prctl = ctypes.CDLL("libc.so.6", use_errno=True).prctl
except OSError:
    _prctl = None


def _die_with_parent() -> None:
    """In the child: SIGKILL when the test process dies, so no agent outlives a crashed test.
    (`ip netns exec` execs the command in place, so the setting reaches the agent.)"""
    if _prctl is not None:
        _prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


@dataclass
class Event:
    t: float  # monotonic time the line reached the test
    kind: str
    detail: str


class AgentProcess:
    """One `swarmd` agent in a namespace; its log lines are kept with their arrival times."""

    def __init__(self, ns: str, config: Path, log_path: Path):
        self.config = config
        self.log_path = log_path
        self.started = time.monotonic()
        self.proc = subprocess.Popen(
            ["ip", "netns", "exec", ns, sys.executable, "-m", "swarmd.cli.agent_main", "--config", str(config)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True,
            cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, preexec_fn=_die_with_parent)
        self.lines: list[tuple[float, str]] = []
        self.events: list[Event] = []
        self.up_at: float | None = None
        self._lock = threading.Lock()
        self._pump = threading.Thread(target=self._read, daemon=True)
        self._pump.start()

    def _read(self) -> None:
        with open(self.log_path, "a") as log:
            for line in self.proc.stdout:
                now = time.monotonic()
                line = line.rstrip("\n")
                log.write(f"[{now:.3f}] {line}\n")
                log.flush()
                with self._lock:
                    self.lines.append((now, line))
                    if self.up_at is None and _UP.search(line):
                        self.up_at = now
                    m = _EVENT.search(line)
                    if m:
                        self.events.append(Event(now, m.group(1), m.group(2)))

    def alive(self) -> bool:
        return self.proc.poll() is None

    def tail(self, n: int = 15) -> str:
        with self._lock:
            return "\n".join(line for _, line in self.lines[-n:])

    def find(self, kind: str, detail: str | None = None, after: float = 0.0, exact: bool = False) -> Event | None:
        """The first event of `kind` that arrived after `after`, with detail equal to `detail`
        (or, unless exact, starting with it and a space: "r02 (timeout)")."""
        with self._lock:
            for e in self.events:
                if e.t > after and e.kind == kind and (
                        detail is None or e.detail == detail or (not exact and e.detail.startswith(detail + " "))):
                    return e
        return None

    def wait(self, kind: str, detail: str | None = None, after: float = 0.0, timeout: float = 10.0,
             exact: bool = False) -> Event:
        deadline = time.monotonic() + timeout
        while True:
            e = self.find(kind, detail, after, exact)
            if e is not None:
                return e
            if not self.alive():
                raise AssertionError(f"agent exited ({self.proc.returncode}) before {kind} {detail}:\n{self.tail()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"no '{kind} {detail}' within {timeout:.1f} s:\n{self.tail()}")
            time.sleep(0.02)

    def wait_up(self, timeout: float = 30.0) -> float:
        deadline = time.monotonic() + timeout
        while self.up_at is None:
            if not self.alive():
                raise AssertionError(f"agent exited ({self.proc.returncode}) while starting:\n{self.tail()}")
            if time.monotonic() > deadline:
                raise AssertionError(f"agent not up within {timeout:.0f} s:\n{self.tail()}")
            time.sleep(0.02)
        return self.up_at

    def kill(self) -> float:
        """SIGKILL (no goodbye on the bus, no wheel stop); returns when it was sent."""
        t = time.monotonic()
        self.proc.kill()
        self.proc.wait(10)
        self._pump.join(5)
        return t

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._pump.join(5)


def tcp_links(lan: RobotLan, agents: dict[str, AgentProcess], listen: dict[str, str]) -> set[tuple[str, str]]:
    """Pairs of robots whose agents hold a direct, established TCP link, read from the kernel
    (`ss -tnp` in each host namespace): a socket of A's process whose far end is B's listening
    endpoint ("addr:port" in `listen`). Peers that only reach each other brokered through a third
    one have no such link; cutting that third one off separates them."""
    owner = {a.proc.pid: rid for rid, a in agents.items() if a.alive()}
    by_endpoint = {ep: rid for rid, ep in listen.items()}
    pairs: set[tuple[str, str]] = set()
    for ns in lan.hosts:
        out = subprocess.run(["ip", "netns", "exec", ns, "ss", "-tnpH", "state", "established"],
                             capture_output=True, text=True).stdout
        for line in out.splitlines():
            fields = line.split()
            remote = fields[3] if len(fields) > 3 else ""
            for pid in re.findall(r"pid=(\d+)", line):
                me, other = owner.get(int(pid)), by_endpoint.get(remote)
                if me and other and me != other:
                    pairs.add(tuple(sorted((me, other))))
    return pairs
