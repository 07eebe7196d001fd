"""A Zenoh config error never prints any part of the file, whatever the error: `swarm router`,
`swarmd --check` and a starting `swarmd` (real subprocesses), and parser_message itself.

Every config below holds a secret (quoted, unquoted, on a second line of a broken string,
non-ASCII, a number, a key, an endpoint, an access-control rule id) next to an error that makes
zenoh's parser or session quote the spot; the secret must appear nowhere in what is printed."""

from __future__ import annotations

import subprocess
import sys

import pytest

from swarmd.zenoh_config import free_tcp_port, parser_message

from deploy_helpers import router_command

SECRET = "S3cr3t-pw"

BROKEN = {
    "quoted": '{\n  mode: "router",\n  transport: { auth: { usrpwd: { user: "robot01" password: "S3cr3t-pw" } } },\n}\n',
    "unquoted": '{\n  mode: "router",\n  transport: { auth: { usrpwd: { user: "robot01", password: S3cr3t-pw } } },\n}\n',
    "multi-line": '{\n  mode: "router",\n  transport: { auth: { usrpwd: { user: "robot01", password: "first\nS3cr3t-pw" } } },\n}\n',
    "unicode": '{\n  mode: "router",\n  transport: { auth: { usrpwd: { user: "robot01", password: «S3cr3t-pw-ünï» } } },\n}\n',
    "integer": '{\n  mode: "router",\n  transport: { auth: { usrpwd: { user: "robot01", password: 31415926 } } },\n}\n',
    "as-a-key": '{\n  mode: "router",\n  transport: { auth: { usrpwd: { user: "robot01", "S3cr3t-pw": "x" } } },\n}\n',
    "endpoint": '{\n  mode: "router",\n  connect: { endpoints: ["S3cr3t-pw"] },\n}\n',
    "mode": '{\n  mode: "S3cr3t-pw",\n}\n',
    "zid": '{\n  id: "S3cr3t-pw",\n}\n',
    "trailing": '{ mode: "router" } S3cr3t-pw\n',
}


def _secrets(name: str) -> list[str]:
    return ["31415926"] if name == "integer" else [SECRET, "S3cr3t", "ünï"]


def _assert_quiet(name: str, out: str, err: str) -> str:
    for secret in _secrets(name):
        assert secret not in out + err, (name, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_router_never_echoes_the_config(tmp_path, name):
    bad = tmp_path / "router.json5"
    bad.write_text(BROKEN[name])
    port = free_tcp_port()
    proc = subprocess.run(router_command() + ["--config", str(bad), "--listen", f"tcp/127.0.0.1:{port}"],
                          capture_output=True, text=True, timeout=30)
    line = _assert_quiet(name, proc.stdout, proc.stderr)
    assert proc.returncode == 2
    assert line.startswith(f"swarm router: error: --config='{bad}': not a valid Zenoh config: ")
    assert " at line " in line  # the position is given, so the operator can find the spot


@pytest.mark.parametrize("name", ["quoted", "unquoted", "multi-line", "unicode", "integer", "as-a-key"])
@pytest.mark.parametrize("check", [True, False], ids=["check", "start"])
def test_agent_never_echoes_the_config(tmp_path, name, check):
    bad = tmp_path / "client.json5"
    bad.write_text(BROKEN[name].replace('"router"', '"client"'))
    robot = tmp_path / "robot.toml"
    robot.write_text(f'robot_id = "r01"\n[zenoh]\nconfig_file = "{bad}"\n')
    cmd = [sys.executable, "-m", "swarmd.cli.agent_main", "--config", str(robot)] + (["--check"] if check else [])
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    line = _assert_quiet(name, proc.stdout, proc.stderr)
    assert proc.returncode == 2
    assert line.startswith(f"swarmd: error: zenoh.config_file='{bad}': not a valid Zenoh config: ")


ACL = """{
  mode: "router",
  access_control: {
    enabled: true,
    default_permission: "deny",
    rules: [{ id: "r", permission: "allow", flows: ["ingress"], messages: ["put"], key_exprs: ["a/**"] }],
    subjects: [{ id: "s", usernames: ["u"] }],
    policies: [{ rules: ["S3cr3t-pw"], subjects: ["s"] }],
  },
}
"""


def test_router_session_error_does_not_quote_the_config(tmp_path):
    # parses, but zenoh.open refuses it with a message that quotes the rule id
    cfg = tmp_path / "router.json5"
    cfg.write_text(ACL)
    port = free_tcp_port()
    proc = subprocess.run(router_command() + ["--config", str(cfg), "--listen", f"tcp/127.0.0.1:{port}"],
                          capture_output=True, text=True, timeout=30)
    line = _assert_quiet("acl", proc.stdout, proc.stderr)
    assert proc.returncode == 1
    assert f"cannot start the router on tcp/127.0.0.1:{port}: " in line and "<...>" in line


def test_agent_session_error_does_not_quote_the_config(tmp_path):
    cfg = tmp_path / "peer.json5"
    cfg.write_text(ACL.replace('"router"', '"peer"'))
    robot = tmp_path / "robot.toml"
    port = free_tcp_port()
    robot.write_text(f'robot_id = "r01"\n[zenoh]\nconfig_file = "{cfg}"\nlisten = ["tcp/127.0.0.1:{port}"]\n')
    proc = subprocess.run([sys.executable, "-m", "swarmd.cli.agent_main", "--config", str(robot)],
                          capture_output=True, text=True, timeout=60)
    line = _assert_quiet("acl", proc.stdout, proc.stderr)
    assert proc.returncode == 2
    assert "cannot open a Zenoh session" in line


class _Raised(Exception):
    pass


@pytest.mark.parametrize("text, expected", [
    # pest (JSON5 syntax): the excerpt of the line is dropped, the grammar's expectation kept
    (' --> 3:61\n  |\n3 |   password: S3cr3t-pw } } },\n  |   ^---\n  |\n  = expected array, boolean, null, '
     'number, object, or string at /root/.cargo/x/lib.rs:1486.',
     "syntax error (expected array, boolean, null, number, object, or string) at line 3, column 61"),
    # serde via zenoh's wrapper: the value is dropped, the schema's expectation kept
    ('JSON error: Message { msg: "invalid type: integer `31415926`, expected a string", location: Some(Location '
     '{ line: 3, column: 61 }) } at /root/.cargo/x/lib.rs:1484.', "invalid type (integer), expected a string at line 3, column 61"),
    ('JSON error: Message { msg: "invalid type: string \\"S3cr3t-pw\\", expected u64", location: Some(Location '
     '{ line: 1, column: 5 }) }', "invalid type (string), expected u64 at line 1, column 5"),
    ('unknown field `S3cr3t-pw`, expected one of `user`, `password`, `dictionary_file`',
     "unknown field, expected one of `user`, `password`, `dictionary_file`"),
    ('unknown field `x`, expected `S3cr3t-pw`, there are no fields', "unknown field"),
    ('unknown variant `S3cr3t-pw`, expected `allow` or `deny`', "unknown value, expected `allow` or `deny`"),
    ('duplicate field `mode`', "duplicate field `mode`"),
    ('YAML error: Error("mode: unknown variant `S3cr3t-pw`, expected one of `router`, `peer`", line: 1, column: 7)',
     "unknown value, expected one of `router`, `peer` at line 1, column 7"),
    ('Endpoints must be of the form <protocol>/<address>[?<metadata>][#<config>]: S3cr3t-pw at /x.rs:615.',
     "invalid endpoint (must be <protocol>/<address>)"),
    ('Invalid id: S3cr3t-pw - invalid digit found in string', "invalid Zenoh id (hexadecimal)"),
    ('something nobody foresaw: S3cr3t-pw', "not accepted by Zenoh (the message is withheld: it would quote the file)"),
])
def test_parser_message_keeps_only_a_fixed_vocabulary(text, expected):
    msg = parser_message(_Raised(text))
    assert msg == expected
    assert "S3cr3t" not in msg and "31415926" not in msg


def test_router_checks_the_files_its_config_names_first(tmp_path):
    creds = tmp_path / "credentials.txt"
    cfg = tmp_path / "router.json5"
    cfg.write_text('{ mode: "router", transport: { auth: { usrpwd: { dictionary_file: "%s" } } } }' % creds)
    port = free_tcp_port()
    cmd = router_command() + ["--config", str(cfg), "--listen", f"tcp/127.0.0.1:{port}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"swarm router: error: --config (transport/auth/usrpwd/dictionary_file)='{creds}': no such file"]
    creds.write_text("robot01:S3cr3t-pw\nsupervisor S3cr3t-pw\n")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    line = _assert_quiet("dictionary", proc.stdout, proc.stderr)
    assert proc.returncode == 2 and "line 2 is not user:password (the line is not shown)" in line
