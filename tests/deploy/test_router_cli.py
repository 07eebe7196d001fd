"""`swarm router` as a real subprocess on a free loopback port: clients meet through it."""

from __future__ import annotations

import signal
import subprocess

import msgpack
import pytest

from swarmd.zenoh_config import free_tcp_port

from deploy_helpers import Inbox, RouterProcess, client_config, publish_until_matched, rewrite, router_command


def test_two_clients_exchange_state_through_the_router(start_router, sessions):
    port = free_tcp_port()
    router = start_router(["--listen", f"tcp/127.0.0.1:{port}"])
    assert any(f"listening on tcp/127.0.0.1:{port}" in line for line in router.stdout)

    robot = sessions(client_config(port))
    supervisor = sessions(client_config(port))
    inbox = Inbox()
    supervisor.declare_subscriber("swarm/s1/robots/*/state", inbox)
    pub = publish_until_matched(robot, "swarm/s1/robots/r1/state")
    assert pub.matching_status.matching, "the router never propagated the subscription"
    state = {"v": 1, "robot": "r1", "seq": 1, "t": 0.5, "pose": [1.0, 2.0, 0.1], "wind": [1.0, 0.0],
             "gas": 0.2, "detection": False}
    pub.put(msgpack.packb(state))
    assert inbox.wait_for(lambda k, p: k == "swarm/s1/robots/r1/state" and msgpack.unpackb(p) == state)


def test_router_from_shipped_config_and_clean_exit_on_sigint(sessions):
    import tempfile
    from pathlib import Path

    port = free_tcp_port()
    with tempfile.TemporaryDirectory() as tmp:
        cfg = rewrite("router.json5", Path(tmp), port)
        router = RouterProcess(["--config", str(cfg)])
        try:
            lines = router.wait_ready()
            assert any(f"listening on tcp/127.0.0.1:{port}" in l for l in lines)
            assert any("lease 2000 ms" in l for l in lines)
            a = sessions(client_config(port))
            assert a.info.routers_zid(), "client sees no router"
        finally:
            rc, err = router.stop(signal.SIGINT)
    assert rc == 0, err
    assert "stopped" in "".join(router.stdout)


def test_sigterm_exits_zero(start_router):
    port = free_tcp_port()
    router = start_router(["--listen", f"tcp/127.0.0.1:{port}"])
    rc, err = router.stop(signal.SIGTERM)
    assert rc == 0, err


def test_port_already_in_use_is_a_clear_error(start_router):
    port = free_tcp_port()
    start_router(["--listen", f"tcp/127.0.0.1:{port}"])
    proc = subprocess.run(router_command() + ["--listen", f"tcp/127.0.0.1:{port}"],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 1
    assert f"cannot start the router on tcp/127.0.0.1:{port}" in proc.stderr


@pytest.mark.parametrize(
    "args, field",
    [
        (["--listen", "7447"], "--listen='7447'"),
        (["--connect", "http/x:1"], "--connect='http/x:1'"),
        (["--config", "/nonexistent/router.json5"], "--config='/nonexistent/router.json5': no such file"),
    ],
)
def test_bad_arguments_name_the_field(args, field, capsys):
    # in process: the `swarm` dispatcher (an argument error never opens a session)
    from swarmd.cli import main as cli

    rc = cli.main(["router", *args])
    assert rc == 2
    assert field in capsys.readouterr().err


def test_broken_config_error_does_not_echo_its_contents(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text('{ mode: "router",\n  transport: { auth: { usrpwd: { user: "r", password: "hunter2-secret" dictionary_file: "x" } } } }\n')
    proc = subprocess.run(router_command() + ["--config", str(bad)], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert "--config=" in proc.stderr and "not a valid Zenoh config" in proc.stderr
    assert "hunter2" not in proc.stderr + proc.stdout
