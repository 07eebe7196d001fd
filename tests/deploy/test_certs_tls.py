"""`swarm certs` (real openssl) and the shipped TLS / mutual-TLS configs run by `swarm router`."""

from __future__ import annotations

import stat
import subprocess

import msgpack
import pytest
import zenoh

from swarmd.zenoh_config import TlsSettings, ZenohSettings, free_tcp_port, to_zenoh_config

from deploy_helpers import Inbox, certs_command, client_config, publish_until_matched, rewrite


def certs_subprocess(*args, check=True):
    """`swarm certs ...` as a separate process (the real entry point)."""
    proc = subprocess.run(certs_command() + list(args), capture_output=True, text=True, timeout=60)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def certs(*args, check=True):
    """The same dispatcher in this process (the `swarm` parser): the CLI's
    arguments, exit codes and messages without paying an interpreter start per call."""
    import contextlib
    import io

    from swarmd.cli import main as cli

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main(["certs", *args])
        except SystemExit as exc:  # argparse errors
            rc = exc.code
    proc = subprocess.CompletedProcess(["swarm", "certs", *args], rc, out.getvalue(), err.getvalue())
    if check:
        assert rc == 0, proc.stderr
    return proc


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """A swarm CA with router/robot/supervisor certificates, and a second, foreign CA."""
    d = tmp_path_factory.mktemp("tls")
    certs("ca", "--dir", str(d))
    certs("issue", "router", "--dir", str(d), "--dns", "localhost", "--ip", "127.0.0.1")
    certs("issue", "robot01", "supervisor", "--dir", str(d))
    foreign = tmp_path_factory.mktemp("foreign")
    certs("ca", "--dir", str(foreign), "--name", "someone else")
    certs("issue", "robot01", "--dir", str(foreign))
    return d, foreign


def openssl(*args) -> str:
    return subprocess.run(["openssl", *args], capture_output=True, text=True, check=True).stdout


def test_certs_layout_modes_and_chain(pki):
    d, _ = pki
    for name in ("ca", "router", "robot01", "supervisor"):
        assert stat.S_IMODE((d / f"{name}.key").stat().st_mode) == 0o600
        assert stat.S_IMODE((d / f"{name}.pem").stat().st_mode) == 0o644
        assert "PRIVATE KEY" in (d / f"{name}.key").read_text()
    out = openssl("verify", "-CAfile", str(d / "ca.pem"), str(d / "router.pem"), str(d / "robot01.pem"))
    assert out.count(": OK") == 2
    text = openssl("x509", "-in", str(d / "router.pem"), "-noout", "-text")
    assert "Subject: CN = router" in text
    assert "DNS:router, DNS:localhost, IP Address:127.0.0.1" in text
    assert "TLS Web Server Authentication, TLS Web Client Authentication" in text
    assert "CA:FALSE" in text
    ca_text = openssl("x509", "-in", str(d / "ca.pem"), "-noout", "-text")
    assert "CA:TRUE" in ca_text


def test_certs_output_never_shows_key_material(tmp_path):
    proc = certs_subprocess("ca", "--dir", str(tmp_path))
    proc2 = certs_subprocess("issue", "robot07", "--dir", str(tmp_path))
    key_body = (tmp_path / "robot07.key").read_text().splitlines()[1]
    assert key_body not in proc.stdout + proc2.stdout + proc.stderr + proc2.stderr
    assert "BEGIN" not in proc.stdout + proc2.stdout


def test_certs_refuse_overwrite_and_bad_input(tmp_path):
    certs("ca", "--dir", str(tmp_path))
    before = (tmp_path / "ca.key").read_bytes()
    again = certs("ca", "--dir", str(tmp_path), check=False)
    assert again.returncode == 2 and "use --force" in again.stderr
    assert (tmp_path / "ca.key").read_bytes() == before
    certs("ca", "--dir", str(tmp_path), "--force")
    assert (tmp_path / "ca.key").read_bytes() != before
    for args, needle in (
        (["issue", "../etc/passwd", "--dir", str(tmp_path)], "name='../etc/passwd'"),
        (["issue", "ca", "--dir", str(tmp_path)], "name='ca'"),
        (["issue", "r1", "--ip", "10.0.0.300", "--dir", str(tmp_path)], "--ip='10.0.0.300'"),
        (["issue", "r1", "--dns", "bad name", "--dir", str(tmp_path)], "--dns='bad name'"),
        (["issue", "r1", "--days", "0", "--dir", str(tmp_path)], "--days=0"),
        (["issue", "r1", "--dir", str(tmp_path / "nowhere")], "no ca.pem there"),
    ):
        proc = certs(*args, check=False)
        assert proc.returncode == 2, (args, proc.stderr)
        assert needle in proc.stderr, (needle, proc.stderr)


def _tls_router(pki, tmp_path, start_router, name):
    d, _ = pki
    port = free_tcp_port()
    cfg = rewrite(name, tmp_path, port, {"/etc/swarmd/tls": str(d)})
    start_router(["--config", str(cfg)])
    return port


def test_tls_client_with_the_ca_connects_and_exchanges(pki, tmp_path, start_router, sessions):
    d, foreign = pki
    port = _tls_router(pki, tmp_path, start_router, "router-tls.json5")
    client_cfg = rewrite("client-tls.json5", tmp_path, port, {"/etc/swarmd/tls": str(d)})
    a = sessions(zenoh.Config.from_file(str(client_cfg)))
    b = sessions(client_config(port, scheme="tls", host="localhost", tls={"root_ca_certificate": str(d / "ca.pem")}))
    inbox = Inbox()
    b.declare_subscriber("swarm/s1/**", inbox)
    pub = publish_until_matched(a, "swarm/s1/robots/r1/state")
    pub.put(msgpack.packb({"v": 1, "robot": "r1", "seq": 3}))
    assert inbox.wait_for(lambda k, p: msgpack.unpackb(p)["seq"] == 3)


def test_tls_router_refuses_wrong_ca_and_plain_tcp(pki, tmp_path, start_router):
    d, foreign = pki
    port = _tls_router(pki, tmp_path, start_router, "router-tls.json5")
    with pytest.raises(zenoh.ZError):  # the router's certificate is not signed by this CA
        zenoh.open(client_config(port, scheme="tls", host="localhost", tls={"root_ca_certificate": str(foreign / "ca.pem")}))
    with pytest.raises(zenoh.ZError):  # plain TCP to the TLS port
        zenoh.open(client_config(port))


def _mtls_client(d, port, name):
    """Built as an agent builds it: [zenoh] tls settings through to_zenoh_config."""
    settings = ZenohSettings(
        mode="client", connect=[f"tls/localhost:{port}"],
        tls=TlsSettings(root_ca_certificate=str(d / "ca.pem"), certificate=str(d / f"{name}.pem"),
                        private_key=str(d / f"{name}.key"), enable_mtls=True),
    )
    cfg = to_zenoh_config(settings)
    cfg.insert_json5("connect/timeout_ms", "3000")
    return cfg


def test_mtls_accepts_swarm_certificates_and_applies_cn_rules(pki, tmp_path, start_router, sessions):
    d, _ = pki
    port = _tls_router(pki, tmp_path, start_router, "router-mtls.json5")
    robot = sessions(_mtls_client(d, port, "robot01"))
    supervisor = sessions(_mtls_client(d, port, "supervisor"))
    sup_inbox, robot_inbox = Inbox(), Inbox()
    supervisor.declare_subscriber("swarm/**", sup_inbox)
    robot.declare_subscriber("swarm/s1/control", robot_inbox)

    state = publish_until_matched(robot, "swarm/s1/robots/robot01/state")
    assert state.matching_status.matching
    robot.put("swarm/s1/control", b"robot-estop")  # CN robot01 may not publish control
    state.put(b"sentinel")
    assert sup_inbox.wait_for(lambda k, p: p == b"sentinel")
    assert all(p != b"robot-estop" for _, p in sup_inbox.items)

    control = publish_until_matched(supervisor, "swarm/s1/control")
    assert control.matching_status.matching
    control.put(msgpack.packb({"v": 1, "cmd": "estop", "t": 0.0, "params": {}}))
    # (the robot's own denied put is in its inbox too: a session delivers its puts to itself locally)
    assert robot_inbox.wait_for(lambda k, p: p != b"robot-estop" and msgpack.unpackb(p)["cmd"] == "estop")


def test_mtls_refuses_no_certificate_and_a_foreign_certificate(pki, tmp_path, start_router):
    d, foreign = pki
    port = _tls_router(pki, tmp_path, start_router, "router-mtls.json5")
    with pytest.raises(zenoh.ZError):  # server-side TLS only, no client certificate
        zenoh.open(client_config(port, scheme="tls", host="localhost",
                                 tls={"root_ca_certificate": str(d / "ca.pem"), "enable_mtls": True}))
    with pytest.raises(zenoh.ZError):  # a robot01 certificate from another CA
        zenoh.open(client_config(port, scheme="tls", host="localhost", tls={
            "root_ca_certificate": str(d / "ca.pem"), "enable_mtls": True,
            "connect_certificate": str(foreign / "robot01.pem"), "connect_private_key": str(foreign / "robot01.key")}))
