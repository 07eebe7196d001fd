"""`swarm acl` configs run by a real `swarm router`: each robot publishes only under its own keys,
the supervisor's commands (the console's `send_estop` among them) reach the robots, an observer's
e-stop reaches no one. Password identities and certificate (mTLS) identities alike.

Negative checks use a sentinel, as in test_zenoh_secure.py: the denied puts go first, then an
allowed put from the same session; Zenoh keeps one session's order on its link, so once the
sentinel has arrived a denied sample that had got through would already be in the inbox.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import threading
import time

import msgpack
import pytest

from swarmd import keys
from swarmd.cli.connect import open_console_session
from swarmd.cli.emergency import send_estop
from swarmd.cli.main import main
from swarmd.errors import ConfigError
from swarmd.messages import pack
from swarmd.zenoh_config import TlsSettings, ZenohSettings, free_tcp_port, to_zenoh_config

from deploy_helpers import Inbox, publish_until_matched, swarm_cmd, swarm_run

S = "lab"
ROBOTS = ("robot01", "robot02")


def state(robot: str, x: float = 1.0) -> bytes:
    return pack("state", {"robot": robot, "seq": 1, "t": 0.0, "pose": [x, 0.0, 0.0], "wind": [1.0, 0.0],
                          "gas": 0.0, "detection": False})


def console_args(port: int, user: str, pwdir, **extra) -> argparse.Namespace:
    return argparse.Namespace(endpoint=f"tcp/127.0.0.1:{port}", zenoh_config=None, user=user,
                              password_file=str(pwdir / f"{user}.password"), swarm=S, timeout=3.0, **extra)


@pytest.fixture
def pw_router(tmp_path, start_router):
    """A router running `swarm acl --credentials` output, with passwords made by the command."""
    port = free_tcp_port()
    creds, pwdir = tmp_path / "credentials.txt", tmp_path / "pw"
    pwdir.mkdir()
    cfg = tmp_path / "router.json5"
    rc = main(["acl", "--robots", ",".join(ROBOTS), "--localisation", "locsvc", "--credentials", str(creds),
               "--make-credentials", "--password-dir", str(pwdir), "--listen", f"tcp/127.0.0.1:{port}",
               "--out", str(cfg)])
    assert rc == 0
    assert oct(creds.stat().st_mode & 0o777) == "0o600"
    start_router(["--config", str(cfg)])

    def member(user: str):
        settings = ZenohSettings(mode="client", connect=[f"tcp/127.0.0.1:{port}"], user=user,
                                 password_file=str(pwdir / f"{user}.password"))
        c = to_zenoh_config(settings)
        c.insert_json5("connect/timeout_ms", "5000")
        return c

    return port, member, pwdir, cfg


def test_a_robot_cannot_speak_for_another(pw_router, sessions):
    port, member, _, _ = pw_router
    r1, r2 = sessions(member("robot01")), sessions(member("robot02"))
    sup = sessions(member("supervisor"))
    sup_inbox, r2_inbox, tokens = Inbox(), Inbox(), Inbox()
    sup.declare_subscriber("swarm/**", sup_inbox)
    r2.declare_subscriber(f"swarm/{S}/**", r2_inbox)
    sup.liveliness().declare_subscriber(keys.liveliness_all(S), tokens, history=True)

    own = publish_until_matched(r1, keys.state(S, "robot01"))
    assert own.matching_status.matching
    for key in (keys.state(S, "robot02"), keys.state_in_cell(S, "robot02", (3, -4)), keys.event(S, "robot02"),
                keys.status(S, "robot02"), keys.ack(S, "robot02"),
                keys.control(S), keys.heartbeat(S), keys.wind(S), keys.pose_fix(S, "robot02")):
        r1.put(key, state("robot02", x=66.0))
    r1.put(keys.state_in_cell(S, "robot01", (3, -4)), state("robot01"))  # its own state in a cell: allowed
    fake_token = r1.liveliness().declare_token(keys.liveliness(S, "robot02"))
    real_token = r1.liveliness().declare_token(keys.liveliness(S, "robot01"))
    r1.put(keys.status(S, "robot01"), pack("status", {"robot": "robot01", "t": 0.0, "running": True, "estop": False,
                                                      "overruns": 0, "loops": 1, "drops": {}}))
    own.put(state("robot01"))  # sentinel

    for inbox in (sup_inbox, r2_inbox):
        assert inbox.wait_for(lambda k, p: k == keys.state(S, "robot01")), "own state not delivered"
        assert not [k for k, _ in inbox.items if "robot02" in k or k.endswith(("/control", "/wind", "/heartbeat"))]
    # robot01's status reaches the supervisor (it did not under the old router-secure.json5)
    assert sup_inbox.wait_for(lambda k, p: k == keys.status(S, "robot01"))
    assert sup_inbox.wait_for(lambda k, p: k == keys.state_in_cell(S, "robot01", (3, -4)))  # scoped own state
    assert tokens.wait_for(lambda k, p: k == keys.liveliness(S, "robot01"))
    assert keys.liveliness(S, "robot02") not in [k for k, _ in tokens.items]
    fake_token.undeclare()
    real_token.undeclare()


def test_supervisor_commands_reach_the_robots_and_an_observers_estop_reaches_no_one(pw_router, sessions):
    port, member, pwdir, _ = pw_router
    inboxes = {}
    for r in ROBOTS:
        s = sessions(member(r))
        inboxes[r] = Inbox()
        s.declare_subscriber(f"swarm/{S}/**", inboxes[r])
    observer = open_console_session(console_args(port, "observer", pwdir))
    supervisor = open_console_session(console_args(port, "supervisor", pwdir))
    try:
        # the observer's e-stop, to everyone and to one robot, then its (allowed) subscriber
        # declaration as a sentinel that the router handles after the denied puts
        send_estop(observer, S, timeout_s=0.3).id
        send_estop(observer, S, "robot01", timeout_s=0.3).id
        observer.declare_subscriber(f"swarm/{S}/probe", lambda s: None)
        probe = publish_until_matched(supervisor, f"swarm/{S}/probe")  # matched: the router has handled it
        assert probe.matching_status.matching
        supervisor.put(keys.heartbeat(S), b"sentinel")
        for inbox in inboxes.values():
            assert inbox.wait_for(lambda k, p: p == b"sentinel")
            assert not [k for k, _ in inbox.items if k.endswith("/control")], "an observer's e-stop got through"

        cid = send_estop(supervisor, S, timeout_s=0.3).id
        one = send_estop(supervisor, S, "robot02", timeout_s=0.3).id
        for key, payload in ((keys.heartbeat(S), b"hb"), (keys.wind(S), b"wind"), (keys.pose_fix(S, "robot01"), b"fix")):
            supervisor.put(key, payload)
        for r, inbox in inboxes.items():
            assert inbox.wait_for(lambda k, p: k == keys.control(S) and msgpack.unpackb(p)["id"] == cid)
            msg = msgpack.unpackb(next(p for k, p in inbox.items if k == keys.control(S)))
            assert msg["cmd"] == "estop" and msg["v"] == 1
            assert inbox.wait_for(lambda k, p: k == keys.heartbeat(S)) and inbox.wait_for(lambda k, p: k == keys.wind(S))
            assert inbox.wait_for(lambda k, p: k == keys.pose_fix(S, "robot01"))
        assert inboxes["robot02"].wait_for(lambda k, p: k == keys.robot_control(S, "robot02")
                                           and msgpack.unpackb(p)["id"] == one)
    finally:
        observer.close()
        supervisor.close()


def test_a_localisation_service_publishes_pose_fixes_only(pw_router, sessions):
    port, member, _, _ = pw_router
    robot = sessions(member("robot01"))
    inbox = Inbox()
    robot.declare_subscriber(f"swarm/{S}/**", inbox)
    loc = sessions(member("locsvc"))
    fix = publish_until_matched(loc, keys.pose_fix(S, "robot01"))
    assert fix.matching_status.matching
    loc.put(keys.control(S), b"estop?")
    loc.put(keys.state(S, "robot02"), state("robot02"))
    fix.put(pack("pose_fix", {"t": 1.0, "pose": [1.0, 2.0, 0.0]}))
    assert inbox.wait_for(lambda k, p: k == keys.pose_fix(S, "robot01"))
    assert [k for k, _ in inbox.items] == [keys.pose_fix(S, "robot01")]


def test_console_lists_robots_through_the_secure_router_and_wrong_credentials_are_one_line(pw_router, sessions, tmp_path):
    port, member, pwdir, _ = pw_router
    robot = sessions(member("robot01"))
    token = robot.liveliness().declare_token(keys.liveliness(S, "robot01"))  # noqa: F841 (held: a dropped token is undeclared)
    pub = robot.declare_publisher(keys.state(S, "robot01"))
    stop = threading.Event()

    def publish():
        while not stop.is_set():
            pub.put(state("robot01", x=2.5))
            time.sleep(0.05)

    th = threading.Thread(target=publish, daemon=True)
    th.start()
    try:
        proc = swarm_run("ls", "--json", "--endpoint", f"tcp/127.0.0.1:{port}", "--user", "observer",
                         "--password-file", str(pwdir / "observer.password"), "--listen", "0.5")
    finally:
        stop.set()
        th.join(5)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["swarm"] == S and [r["robot"] for r in doc["robots"]] == ["robot01"]
    assert doc["robots"][0]["pose"] == [2.5, 0.0, 0.0]

    wrong = tmp_path / "wrong.password"
    wrong.write_text("not-the-password\n")
    for user, pw in (("observer", wrong), ("mallory", wrong)):
        t0 = time.monotonic()
        proc = swarm_run("ls", "--endpoint", f"tcp/127.0.0.1:{port}", "--user", user, "--password-file", str(pw),
                         "--timeout", "2")
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
        assert "cannot open a Zenoh session within 2 s" in proc.stderr and "not-the-password" not in proc.stderr
        assert time.monotonic() - t0 < 12
    proc = swarm_run("ls", "--endpoint", f"tcp/127.0.0.1:{port}", "--timeout", "2")  # no credentials at all
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1


def test_acl_bad_input_is_one_line(tmp_path):
    creds = tmp_path / "creds.txt"
    creds.write_text("robot01:pw1\nsupervisor:pw2\n")
    for argv, field in (
        (["--robots", "robot01,robot/2", "--credentials", str(creds)], "--robots"),
        (["--robots", "robot01,robot01", "--credentials", str(creds)], "--robots"),
        (["--robots", "robot01", "--supervisor", "robot01", "--credentials", str(creds)], "identities"),
        (["--robots", "robot01", "--credentials", str(creds)], "--credentials"),  # no line for observer
        (["--robots", "robot01", "--mtls", "--password-dir", str(tmp_path)], "--password-dir"),
        (["--robots", "robot01", "--credentials", str(creds), "--listen", "0.0.0.0:7447"], "--listen"),
    ):
        with pytest.raises(ConfigError) as exc:
            from swarmd.cli import acl

            parser = argparse.ArgumentParser()
            sub = parser.add_subparsers()
            acl.register(sub)
            acl.cmd_acl(parser.parse_args(["acl", *argv]))
        assert exc.value.field == field, (argv, exc.value)
        assert "pw1" not in str(exc.value) and "pw2" not in str(exc.value)
    creds.write_text("robot01 pw-secret-77\n")
    proc = subprocess.run([*swarm_cmd(), "acl", "--robots", "robot01", "--credentials", str(creds)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "pw-secret-77" not in proc.stderr


# ---------------------------------------------------------------- mutual TLS
@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("acl-tls")
    for args in (["ca"], ["issue", "router", "--dns", "localhost", "--ip", "127.0.0.1"],
                 ["issue", "robot01", "robot02", "supervisor", "observer"]):
        assert main(["certs", *args, "--dir", str(d)]) == 0
    return d


def test_mtls_identities_are_bound_to_their_keys_by_certificate_name(pki, tmp_path, start_router, sessions):
    port = free_tcp_port()
    cfg = tmp_path / "router-mtls.json5"
    assert main(["acl", "--robots", ",".join(ROBOTS), "--mtls", "--tls-dir", str(pki),
                 "--listen", f"tls/127.0.0.1:{port}", "--out", str(cfg)]) == 0
    start_router(["--config", str(cfg)])

    def client(name):
        settings = ZenohSettings(mode="client", connect=[f"tls/localhost:{port}"],
                                 tls=TlsSettings(root_ca_certificate=str(pki / "ca.pem"), certificate=str(pki / f"{name}.pem"),
                                                 private_key=str(pki / f"{name}.key"), enable_mtls=True))
        c = to_zenoh_config(settings)
        c.insert_json5("connect/timeout_ms", "5000")
        return sessions(c)

    r1, r2, sup, obs = (client(n) for n in ("robot01", "robot02", "supervisor", "observer"))
    inbox = Inbox()
    r2.declare_subscriber(f"swarm/{S}/**", inbox)
    own = publish_until_matched(r1, keys.state(S, "robot01"))
    assert own.matching_status.matching
    r1.put(keys.state(S, "robot02"), state("robot02", 66.0))
    r1.put(keys.event(S, "robot02"), b"forged")
    send_estop(obs, S, timeout_s=0.3).id
    obs.declare_subscriber(f"swarm/{S}/probe", lambda s: None)
    own.put(state("robot01"))  # sentinel of robot01's puts
    probe = publish_until_matched(sup, f"swarm/{S}/probe")  # the observer's declaration has been handled
    assert probe.matching_status.matching
    sup.put(keys.heartbeat(S), b"sentinel")
    assert inbox.wait_for(lambda k, p: k == keys.state(S, "robot01"))
    assert inbox.wait_for(lambda k, p: p == b"sentinel")
    assert not [k for k, _ in inbox.items if k in (keys.state(S, "robot02"), keys.event(S, "robot02"), keys.control(S))]
    cid = send_estop(sup, S, timeout_s=0.3).id
    assert inbox.wait_for(lambda k, p: k == keys.control(S) and msgpack.unpackb(p)["id"] == cid)
