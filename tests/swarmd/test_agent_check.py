"""`swarmd --check`: bounds on every timeout and rate, and every file the config names read and
validated (law, Zenoh config and the files it names, password and TLS files, [driver] files).

Each bad input is one line on stderr naming the field and the value, exit status 2; each test
runs the real `swarmd` entry point in a subprocess, on real files, FIFOs and /dev/zero."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from swarmd.config import load_config_dict
from swarmd.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
ZENOH = REPO / "deploy" / "zenoh"
EXAMPLE = (REPO / "deploy" / "robot.example.toml").read_text()


def _check(tmp_path, toml_text: str):
    cfg = tmp_path / "robot.toml"
    cfg.write_text(toml_text)
    r = subprocess.run([sys.executable, "-m", "swarmd.cli.agent_main", "--config", str(cfg), "--check"],
                       capture_output=True, text=True, timeout=60)
    return r.returncode, r.stdout, r.stderr


def _refused(tmp_path, toml_text: str, expected: str):
    rc, out, err = _check(tmp_path, toml_text)
    assert rc == 2, (rc, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("swarmd: error: ") and expected in lines[0], lines[0]
    return lines[0]


# ---------------------------------------------------------------- bounds on timeouts and rates

@pytest.mark.parametrize("field, value, bound", [
    ("lockstep_peer_wait_s", 1e10, "less than or equal to 30"),  # crashed the first tick (TIMEOUT_MAX)
    ("stale_sensor_s", 1e11, "less than or equal to 2"),  # silently killed the watchdog thread
    ("stale_sensor_s", 0.001, "greater than or equal to 0.05"),  # a busy watchdog loop
    ("peer_timeout_s", 1e9, "less than or equal to 60"),
    ("overrun_factor", 1e6, "less than or equal to 100"),
    ("rate_hz", 0.01, "greater than or equal to 0.5"),
    ("rate_hz", 1000, "less than or equal to 100"),
    ("lockstep_peer_wait_s", float("inf"), "finite number"),
    ("stale_sensor_s", float("nan"), "finite number"),
])
def test_every_agent_timeout_and_rate_is_bounded(field, value, bound):
    with pytest.raises(ConfigError) as info:
        load_config_dict({"robot_id": "r01", "agent": {field: value}})
    assert info.value.field == f"agent.{field}"
    assert bound in info.value.reason


@pytest.mark.parametrize("line, expected", [
    ("lockstep_peer_wait_s = 1e10", "agent.lockstep_peer_wait_s=10000000000.0: Input should be less than or equal to 30"),
    ("stale_sensor_s = 1e11", "agent.stale_sensor_s=100000000000.0: Input should be less than or equal to 2"),
])
def test_swarmd_check_refuses_the_timeouts_that_crashed_the_agent(tmp_path, line, expected):
    _refused(tmp_path, f'robot_id = "r01"\n[agent]\n{line}\n', expected)


def test_zenoh_link_timings_are_bounded():
    for field, value in (("lease_ms", 10**8), ("keep_alive", 1000), ("lease_ms", 10)):
        with pytest.raises(ConfigError) as info:
            load_config_dict({"robot_id": "r01", "zenoh": {field: value}})
        assert info.value.field == f"zenoh.{field}"


# ---------------------------------------------------------------- the Zenoh config and its files

def test_missing_zenoh_config_file(tmp_path):
    missing = tmp_path / "client.json5"
    _refused(tmp_path, f'robot_id = "r01"\n[zenoh]\nconfig_file = "{missing}"\n',
             f"zenoh.config_file='{missing}': no such file")


def test_zenoh_config_file_that_never_ends(tmp_path):
    link = tmp_path / "client.json5"
    link.symlink_to("/dev/zero")
    _refused(tmp_path, f'robot_id = "r01"\n[zenoh]\nconfig_file = "{link}"\n',
             f"zenoh.config_file='{link}': is a character device, not a regular file")


def test_zenoh_config_file_with_another_suffix(tmp_path):
    cfg = tmp_path / "client.conf"
    cfg.write_text("{}")
    _refused(tmp_path, f'robot_id = "r01"\n[zenoh]\nconfig_file = "{cfg}"\n',
             f"zenoh.config_file='{cfg}': a Zenoh config is a .json5, .json, .yaml, .yml file")


def test_broken_zenoh_config_file(tmp_path):
    cfg = tmp_path / "client.json5"
    cfg.write_text('{\n  mode: "client",\n  connect: { endpoints: ["tcp/127.0.0.1:7447"] \n')
    _refused(tmp_path, f'robot_id = "r01"\n[zenoh]\nconfig_file = "{cfg}"\n',
             f"zenoh.config_file='{cfg}': not a valid Zenoh config: syntax error")


def _client_with(tmp_path, tls: dict | None = None, usrpwd: dict | None = None) -> Path:
    transport: dict = {"link": {"tx": {"lease": 2000, "keep_alive": 4}}}
    if tls:
        transport["link"]["tls"] = tls
    if usrpwd:
        transport["auth"] = {"usrpwd": usrpwd}
    doc = {"mode": "client", "connect": {"endpoints": ["tls/127.0.0.1:7447"]}, "transport": transport}
    path = tmp_path / "client.json5"
    path.write_text(json.dumps(doc, indent=2))
    return path


def test_files_named_inside_the_zenoh_config_are_checked(tmp_path):
    ca = tmp_path / "ca.pem"
    cfg = _client_with(tmp_path, tls={"root_ca_certificate": str(ca)})
    toml = f'robot_id = "r01"\n[zenoh]\nconfig_file = "{cfg}"\n'
    _refused(tmp_path, toml, f"zenoh.config_file (transport/link/tls/root_ca_certificate)='{ca}': no such file")
    ca.write_text("not a certificate\n")
    _refused(tmp_path, toml, f"root_ca_certificate)='{ca}': is not a PEM file (no -----BEGIN line)")


def test_tls_key_that_is_a_certificate(tmp_path):
    pem = "-----BEGIN CERTIFICATE-----\nMIIB\n-----END CERTIFICATE-----\n"
    (tmp_path / "ca.pem").write_text(pem)
    (tmp_path / "robot.pem").write_text(pem)
    (tmp_path / "robot.key").write_text(pem)
    cfg = _client_with(tmp_path, tls={"root_ca_certificate": str(tmp_path / "ca.pem"),
                                      "connect_certificate": str(tmp_path / "robot.pem"),
                                      "connect_private_key": str(tmp_path / "robot.key")})
    _refused(tmp_path, f'robot_id = "r01"\n[zenoh]\nconfig_file = "{cfg}"\n',
             f"(transport/link/tls/connect_private_key)='{tmp_path / 'robot.key'}': holds no PEM private key")


def test_credentials_dictionary_with_a_bad_line_never_shows_it(tmp_path):
    creds = tmp_path / "credentials.txt"
    creds.write_text("robot01:pw1\nrobot02 hunter2-secret\n")
    cfg = _client_with(tmp_path, usrpwd={"dictionary_file": str(creds)})
    line = _refused(tmp_path, f'robot_id = "r01"\n[zenoh]\nconfig_file = "{cfg}"\n',
                    f"(transport/auth/usrpwd/dictionary_file)='{creds}': line 2 is not user:password")
    assert "hunter2" not in line and "pw1" not in line
    creds.write_text("\n\n")
    _refused(tmp_path, f'robot_id = "r01"\n[zenoh]\nconfig_file = "{cfg}"\n', "holds no user:password line")


@pytest.mark.parametrize("make, reason", [
    (lambda p: p.symlink_to("/dev/zero"), "is a character device, not a regular file"),
    (lambda p: os.mkfifo(p), "is a FIFO, not a regular file"),
    (lambda p: p.write_text("\n"), "file is empty"),
    (lambda p: p.write_bytes(b"\xffpassword\n"), "is not UTF-8 text"),
    (lambda p: p.write_text("x" * 5000), "is 4.9 KiB, more than the 4.0 KiB allowed"),
])
def test_password_file(tmp_path, make, reason):
    pw = tmp_path / "robot.password"
    make(pw)
    _refused(tmp_path, f'robot_id = "r01"\n[zenoh]\nuser = "r01"\npassword_file = "{pw}"\n',
             f"zenoh.password_file='{pw}': {reason}")


def test_zenoh_tls_table_files(tmp_path):
    key = tmp_path / "robot.key"
    _refused(tmp_path, f'robot_id = "r01"\n[zenoh]\nmode = "client"\nconnect = ["tls/127.0.0.1:7447"]\n'
                       f'[zenoh.tls]\ncertificate = "{tmp_path / "robot.pem"}"\nprivate_key = "{key}"\n',
             f"zenoh.tls.certificate='{tmp_path / 'robot.pem'}': no such file")


# ---------------------------------------------------------------- the [driver] table's files

def _hardware(tmp_path, calibration: Path | None) -> str:
    text = EXAMPLE.replace('config_file = "/etc/swarmd/zenoh/peer-multicast.json5"',
                           f'config_file = "{ZENOH / "peer-multicast.json5"}"')
    if calibration is not None:
        text = text.replace('# calibration = "/etc/swarmd/gas-calibration.json"', f'calibration = "{calibration}"')
    return text


def test_driver_calibration_file_is_checked(tmp_path):
    cal = tmp_path / "gas-calibration.json"
    _refused(tmp_path, _hardware(tmp_path, cal), f"driver.gas.calibration='{cal}': no such file")
    cal.write_text(json.dumps({"schema": "swarmd.gas-calibration/1", "channels": [{"name": "tgs2620",
                                                                                 "r0_ohm": "ten"}]}))
    _refused(tmp_path, _hardware(tmp_path, cal), "driver.gas.calibration.channels[0].r0_ohm='ten': must be a finite")
    cal.unlink()
    cal.symlink_to("/dev/zero")
    _refused(tmp_path, _hardware(tmp_path, cal), f"driver.gas.calibration='{cal}': is a character device")


def test_ok_line_lists_the_files_checked_and_the_devices_not_required(tmp_path):
    cal = tmp_path / "gas-calibration.json"
    cal.write_text(json.dumps({"schema": "swarmd.gas-calibration/1",
                               "channels": [{"name": "tgs2620", "r0_ohm": 12000.0}]}))
    rc, out, err = _check(tmp_path, _hardware(tmp_path, cal))
    assert rc == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 1
    line = lines[0]
    assert ": ok (robot robot01, swarm lab, driver hardware)" in line
    assert f"files checked: zenoh.config_file={ZENOH / 'peer-multicast.json5'}, driver.gas.calibration={cal}" in line
    # the serial devices do not exist on this machine: listed, not required
    assert ("devices not checked (may be unplugged at boot): driver.roomba.port=/dev/swarmd/roomba, "
            "driver.urg.port=/dev/swarmd/urg, driver.gas.port=/dev/swarmd/gas") in line
