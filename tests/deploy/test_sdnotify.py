"""sd_notify against a real AF_UNIX datagram socket, as systemd's manager listens for it."""

from __future__ import annotations

import os
import socket
import uuid

import pytest

from swarmd import sdnotify


@pytest.fixture
def path_socket(tmp_path, monkeypatch):
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(2.0)
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    yield sock
    sock.close()


@pytest.fixture
def abstract_socket(monkeypatch):
    name = f"swarmd-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    sock.settimeout(2.0)
    monkeypatch.setenv("NOTIFY_SOCKET", "@" + name)
    yield sock
    sock.close()


def test_notify_on_a_filesystem_socket(path_socket):
    assert sdnotify.notify("READY=1") is True
    assert path_socket.recv(4096) == b"READY=1"


def test_notify_on_an_abstract_socket(abstract_socket):
    assert sdnotify.ready("control loop at 10 Hz") is True
    assert abstract_socket.recv(4096) == b"READY=1\nSTATUS=control loop at 10 Hz"
    assert sdnotify.watchdog() is True
    assert abstract_socket.recv(4096) == b"WATCHDOG=1"
    assert sdnotify.stopping() is True
    assert abstract_socket.recv(4096) == b"STOPPING=1"


def test_without_notify_socket_nothing_is_sent(monkeypatch):
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert sdnotify.notify("READY=1") is False


def test_a_dead_socket_path_returns_false_and_does_not_raise(tmp_path, monkeypatch):
    monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "nobody-listens"))
    assert sdnotify.notify("READY=1") is False
    monkeypatch.setenv("NOTIFY_SOCKET", "relative/name")
    assert sdnotify.notify("READY=1") is False


def test_watchdog_period_respects_watchdog_pid(monkeypatch):
    monkeypatch.setenv("WATCHDOG_USEC", "3000000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    assert sdnotify.watchdog_period_s() == 3.0
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    assert sdnotify.watchdog_period_s() == 3.0
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid() + 1))  # meant for another process
    assert sdnotify.watchdog_period_s() is None
    monkeypatch.delenv("WATCHDOG_PID")
    for bad in ("", "0", "abc", "-5"):
        monkeypatch.setenv("WATCHDOG_USEC", bad)
        assert sdnotify.watchdog_period_s() is None


def test_feeder_sends_at_most_once_per_half_period(abstract_socket):
    now = [100.0]
    feeder = sdnotify.WatchdogFeeder(period_s=2.0, clock=lambda: now[0])
    sent = []
    for _ in range(40):  # 4 s of a 10 Hz loop
        sent.append(feeder.tick())
        now[0] += 0.1
    assert sum(sent) == 4 and feeder.sent == 4  # at t = 0, 1, 2, 3 s
    abstract_socket.settimeout(0.5)
    got = [abstract_socket.recv(64) for _ in range(4)]
    assert got == [b"WATCHDOG=1"] * 4
    with pytest.raises(socket.timeout):
        abstract_socket.recv(64)


def test_feeder_disabled_without_watchdog(monkeypatch):
    monkeypatch.delenv("WATCHDOG_USEC", raising=False)
    feeder = sdnotify.WatchdogFeeder()
    assert not feeder.enabled
    assert feeder.tick() is False
