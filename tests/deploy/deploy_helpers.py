"""Helpers of the deploy tests: real `swarm router` subprocesses, real Zenoh client sessions
on loopback (explicit endpoints, multicast off), and shipped configs rewritten into temp copies."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
ZENOH_DIR = REPO / "deploy" / "zenoh"


def router_command() -> list[str]:
    """`swarm router` (the console script when installed, else `python -m swarmd.cli router`)."""
    swarm = Path(sys.executable).with_name("swarm")
    if swarm.exists():
        return [str(swarm), "router"]
    return [sys.executable, "-m", "swarmd.cli", "router"]


def certs_command() -> list[str]:
    swarm = Path(sys.executable).with_name("swarm")
    if swarm.exists():
        return [str(swarm), "certs"]
    return [sys.executable, "-m", "swarmd.cli", "certs"]


def swarm_cmd() -> list[str]:
    """`swarm` (the console script when installed, else `python -m swarmd.cli`)."""
    swarm = Path(sys.executable).with_name("swarm")
    return [str(swarm)] if swarm.exists() else [sys.executable, "-m", "swarmd.cli"]


def swarm_run(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """`swarm ARGS` as a subprocess, output captured."""
    return subprocess.run(swarm_cmd() + list(args), capture_output=True, text=True, timeout=timeout)


def rewrite(name: str, tmp_path: Path, port: int, replacements: dict[str, str] | None = None) -> Path:
    """A temp copy of a shipped config with its port(s) and /etc paths pointed at the test's."""
    text = (ZENOH_DIR / name).read_text()
    text = text.replace("0.0.0.0:7447", f"127.0.0.1:{port}").replace("router.swarm.lan:7447", f"localhost:{port}")
    text = text.replace("192.168.50.1:7447", f"127.0.0.1:{port}")
    for old, new in (replacements or {}).items():
        text = text.replace(old, new)
    out = tmp_path / name
    out.write_text(text)
    return out


class RouterProcess:
    def __init__(self, args: list[str]):
        self.proc = subprocess.Popen(
            router_command() + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.stdout: list[str] = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self):
        for line in self.proc.stdout:
            self.stdout.append(line)
            self.lines.put(line)

    def wait_ready(self, timeout: float = 20.0) -> list[str]:
        """Lines printed up to the 'stop with' line (which comes after the session is open)."""
        seen, deadline = [], time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                if self.proc.poll() is not None:
                    raise AssertionError(f"router exited {self.proc.returncode}: {self.proc.stderr.read()}")
                continue
            seen.append(line)
            if "stop with SIGINT or SIGTERM" in line:
                return seen
        raise AssertionError(f"router not ready after {timeout} s: {seen}")

    def stop(self, sig=signal.SIGTERM, timeout: float = 15.0) -> tuple[int, str]:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        return rc, self.proc.stderr.read()


@pytest.fixture
def start_router():
    started: list[RouterProcess] = []

    def _start(args: list[str]) -> RouterProcess:
        r = RouterProcess(args)
        started.append(r)
        r.wait_ready()
        return r

    yield _start
    for r in started:
        r.stop()


@pytest.fixture
def sessions():
    """Open Zenoh sessions; all closed at teardown (a session left open keeps the interpreter alive)."""
    import zenoh

    opened = []

    def _open(cfg):
        s = zenoh.open(cfg)
        opened.append(s)
        return s

    yield _open
    for s in opened:
        try:
            s.close()
        except Exception:
            pass


def client_config(port: int, *, user: str | None = None, password: str | None = None,
                  scheme: str = "tcp", host: str = "127.0.0.1", tls: dict | None = None, timeout_ms: int = 1500):
    """A client of the router on loopback; fails after `timeout_ms` instead of retrying forever."""
    import json

    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", json.dumps([f"{scheme}/{host}:{port}"]))
    cfg.insert_json5("connect/timeout_ms", str(timeout_ms))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    if user is not None:
        cfg.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password}))
    if tls:
        cfg.insert_json5("transport/link/tls", json.dumps(tls))
    return cfg


class Inbox:
    """Collects (key, payload) from a subscriber callback; wait_for() polls with a deadline."""

    def __init__(self):
        self.items: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()

    def __call__(self, sample):
        with self._lock:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes()))

    def wait_for(self, pred, timeout: float = 3.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if any(pred(k, p) for k, p in self.items):
                    return True
            time.sleep(0.02)
        return False


def publish_until_matched(session, key: str, timeout: float = 5.0):
    """A publisher that has seen a matching subscriber (so a put is not lost to declaration lag)."""
    pub = session.declare_publisher(key)
    deadline = time.monotonic() + timeout
    while not pub.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.02)
    return pub
