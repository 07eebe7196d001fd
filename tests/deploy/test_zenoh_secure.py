"""deploy/zenoh/router-secure.json5 run by `swarm router`: user/password authentication and the
access-control rules (only robots publish state, only the supervisor publishes control/e-stop).

Negative checks use a sentinel: the denied puts are sent first, then an allowed put from the same
session; Zenoh keeps a session's order on one link, so once the sentinel has arrived a denied
sample that had got through would already be in the inbox.
"""

from __future__ import annotations


import msgpack
import pytest
import zenoh

from swarmd.zenoh_config import ZenohSettings, free_tcp_port, to_zenoh_config

from deploy_helpers import Inbox, client_config, publish_until_matched, rewrite

PASSWORDS = {"robot01": "pw-robot01-x7", "robot02": "pw-robot02-k2", "supervisor": "pw-sup-q9", "observer": "pw-obs-z4"}


@pytest.fixture
def secure_router(tmp_path, start_router):
    port = free_tcp_port()
    creds = tmp_path / "credentials.txt"
    creds.write_text("".join(f"{u}:{p}\n" for u, p in PASSWORDS.items()))
    creds.chmod(0o600)
    cfg = rewrite("router-secure.json5", tmp_path, port, {"/etc/swarmd/zenoh/credentials.txt": str(creds)})
    router = start_router(["--config", str(cfg)])
    return port, router, tmp_path


def member(port, tmp_path, user):
    """A client config built the way the agent builds it: ZenohSettings with a password file."""
    pw = tmp_path / f"{user}.password"
    pw.write_text(PASSWORDS[user] + "\n")
    settings = ZenohSettings(mode="client", connect=[f"tcp/127.0.0.1:{port}"], user=user, password_file=str(pw))
    cfg = to_zenoh_config(settings)
    cfg.insert_json5("connect/timeout_ms", "5000")
    return cfg


def test_no_credentials_or_a_wrong_password_cannot_connect(secure_router):
    port, _, _ = secure_router
    with pytest.raises(zenoh.ZError):
        zenoh.open(client_config(port))
    with pytest.raises(zenoh.ZError):
        zenoh.open(client_config(port, user="robot01", password="not-the-password"))
    with pytest.raises(zenoh.ZError):
        zenoh.open(client_config(port, user="mallory", password="whatever"))


def test_robot_publishes_state_but_not_control(secure_router, sessions):
    port, _, tmp = secure_router
    robot = sessions(member(port, tmp, "robot01"))
    supervisor = sessions(member(port, tmp, "supervisor"))
    other_robot = sessions(member(port, tmp, "robot02"))
    sup_inbox, r2_inbox = Inbox(), Inbox()
    supervisor.declare_subscriber("swarm/**", sup_inbox)
    other_robot.declare_subscriber("swarm/s1/**", r2_inbox)

    state_pub = publish_until_matched(robot, "swarm/s1/robots/robot01/state")
    assert state_pub.matching_status.matching
    estop = msgpack.packb({"v": 1, "cmd": "estop", "t": 1.0, "params": {}})
    robot.put("swarm/s1/control", estop)
    robot.put("swarm/s1/robots/robot02/control", estop)
    robot.put("swarm/s1/wind", msgpack.packb({"v": 1, "t": 1.0, "wind": [9.0, 0.0]}))
    state_pub.put(msgpack.packb({"v": 1, "robot": "robot01", "seq": 1}))  # sentinel

    for inbox in (sup_inbox, r2_inbox):
        assert inbox.wait_for(lambda k, p: k == "swarm/s1/robots/robot01/state"), "robot state was not delivered"
        keys = [k for k, _ in inbox.items]
        assert "swarm/s1/control" not in keys
        assert "swarm/s1/robots/robot02/control" not in keys
        assert "swarm/s1/wind" not in keys


def test_supervisor_publishes_control_and_estop(secure_router, sessions):
    port, _, tmp = secure_router
    supervisor = sessions(member(port, tmp, "supervisor"))
    robot = sessions(member(port, tmp, "robot02"))
    inbox = Inbox()
    robot.declare_subscriber("swarm/s1/**", inbox)
    pub = publish_until_matched(supervisor, "swarm/s1/control")
    assert pub.matching_status.matching
    pub.put(msgpack.packb({"v": 1, "cmd": "estop", "t": 2.0, "params": {}}))
    supervisor.put("swarm/s1/robots/robot02/control", msgpack.packb({"v": 1, "cmd": "start", "t": 2.1, "params": {}}))
    assert inbox.wait_for(lambda k, p: k == "swarm/s1/control" and msgpack.unpackb(p)["cmd"] == "estop")
    assert inbox.wait_for(lambda k, p: k == "swarm/s1/robots/robot02/control")


def test_supervisor_and_observer_cannot_fake_robot_state(secure_router, sessions):
    port, _, tmp = secure_router
    supervisor = sessions(member(port, tmp, "supervisor"))
    observer = sessions(member(port, tmp, "observer"))
    robot = sessions(member(port, tmp, "robot01"))
    inbox = Inbox()
    robot.declare_subscriber("swarm/s1/**", inbox)
    pub = publish_until_matched(supervisor, "swarm/s1/control")
    assert pub.matching_status.matching
    observer.put("swarm/s1/robots/robot09/state", b"fake")
    observer.put("swarm/s1/control", b"fake")
    supervisor.put("swarm/s1/robots/robot09/state", b"fake")
    # Sentinels: the supervisor's allowed put, and the observer's (allowed) subscriber declaration,
    # which the router handles after the observer's earlier, denied puts.
    observer.declare_subscriber("swarm/s1/probe", lambda s: None)
    probe = publish_until_matched(supervisor, "swarm/s1/probe")
    assert probe.matching_status.matching
    pub.put(b"sentinel")
    assert inbox.wait_for(lambda k, p: p == b"sentinel")
    assert all(p != b"fake" for _, p in inbox.items)


def test_liveliness_of_a_robot_reaches_the_supervisor(secure_router, sessions):
    port, _, tmp = secure_router
    supervisor = sessions(member(port, tmp, "supervisor"))
    inbox = Inbox()
    supervisor.liveliness().declare_subscriber("swarm/s1/robots/*", inbox, history=True)
    robot = sessions(member(port, tmp, "robot01"))
    token = robot.liveliness().declare_token("swarm/s1/robots/robot01")
    assert inbox.wait_for(lambda k, p: k == "swarm/s1/robots/robot01")
    token.undeclare()


def test_router_output_holds_no_secret(secure_router, sessions):
    port, router, tmp = secure_router
    sessions(member(port, tmp, "robot01"))
    rc, err = router.stop()
    assert rc == 0, err
    text = "".join(router.stdout) + err
    for pw in PASSWORDS.values():
        assert pw not in text
