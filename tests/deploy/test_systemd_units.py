"""The shipped systemd units: always parsed and checked key by key; additionally run through
`systemd-analyze verify` and `systemd-analyze security --offline` when systemd-analyze exists.
Each test prints which check ran (visible with -s / in -ra reports)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from deploy_helpers import REPO

UNITS = REPO / "deploy" / "systemd"
AGENT = UNITS / "swarmd.service"
ROUTER = UNITS / "swarm-router.service"


def parse_unit(path: Path) -> dict[str, list[tuple[str, str]]]:
    """systemd's INI dialect: [Section], Key=Value, repeated keys accumulate, # and ; comments."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current = None
    for n, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], [])
            continue
        assert current is not None, f"{path.name}:{n}: key outside a section"
        key, sep, value = line.partition("=")
        assert sep and re.fullmatch(r"[A-Za-z][A-Za-z0-9]*", key), f"{path.name}:{n}: not Key=Value: {raw!r}"
        current.append((key, value))
    return sections


def values(unit, section, key) -> list[str]:
    return [v for k, v in unit.get(section, []) if k == key]


def one(unit, section, key) -> str:
    got = values(unit, section, key)
    assert len(got) == 1, f"[{section}] {key}: expected one value, got {got}"
    return got[0]


def test_agent_unit_keys():
    print("check: parsed deploy/systemd/swarmd.service and checked its keys")
    u = parse_unit(AGENT)
    assert set(u) == {"Unit", "Service", "Install"}
    assert one(u, "Service", "Type") == "notify"
    assert one(u, "Service", "NotifyAccess") == "main"
    watchdog = one(u, "Service", "WatchdogSec")
    assert re.fullmatch(r"\d+s", watchdog) and 1 <= int(watchdog[:-1]) <= 10
    assert one(u, "Service", "Restart") == "on-failure"
    assert one(u, "Service", "ExecStart") == "/opt/swarmd/venv/bin/swarmd --config /etc/swarmd/robot.toml"
    assert one(u, "Service", "User") == "swarmd"
    assert "dialout" in one(u, "Service", "SupplementaryGroups").split()
    # hardening that must be there ...
    for key, expected in (("NoNewPrivileges", "yes"), ("ProtectSystem", "strict"), ("ProtectHome", "yes"),
                          ("PrivateTmp", "yes"), ("DevicePolicy", "closed"), ("CapabilityBoundingSet", "")):
        assert one(u, "Service", key) == expected, key
    # ... while the serial devices stay reachable
    assert values(u, "Service", "PrivateDevices") in ([], ["no"]), "PrivateDevices would hide /dev/ttyUSB* and /dev/ttyACM*"
    allowed = {v.split()[0] for v in values(u, "Service", "DeviceAllow")}
    assert {"char-ttyUSB", "char-ttyACM"} <= allowed
    assert all(v.split()[1] == "rw" for v in values(u, "Service", "DeviceAllow"))
    families = one(u, "Service", "RestrictAddressFamilies").split()
    assert {"AF_INET", "AF_UNIX"} <= set(families)  # Zenoh and sd_notify
    assert one(u, "Install", "WantedBy") == "multi-user.target"
    assert "network-online.target" in one(u, "Unit", "After")


def test_router_unit_keys():
    print("check: parsed deploy/systemd/swarm-router.service and checked its keys")
    u = parse_unit(ROUTER)
    assert one(u, "Service", "Type") == "notify"
    assert one(u, "Service", "Restart") == "on-failure"
    assert one(u, "Service", "ExecStart").startswith("/opt/swarmd/venv/bin/swarm router --config ")
    assert one(u, "Service", "PrivateDevices") == "yes"  # a router needs no devices
    assert one(u, "Service", "WatchdogSec")


def test_watchdog_is_fed_often_enough_by_a_10hz_loop():
    """WatchdogFeeder feeds every WatchdogSec/2; the agent's loop runs at 10 Hz, so the watchdog
    must be at least a few control periods long, and long enough to ride out one slow Zenoh put."""
    from swarmd.sdnotify import WatchdogFeeder

    seconds = int(one(parse_unit(AGENT), "Service", "WatchdogSec")[:-1])
    feeder = WatchdogFeeder(period_s=seconds)
    assert feeder.period_s / 2 >= 10 * 0.1


def _runnable_copy(unit: Path, tmp_path: Path) -> Path:
    """verify checks that ExecStart's binary exists; on a build machine /opt/swarmd is not installed,
    so the copy points it at /bin/true (every other line is unchanged)."""
    text = re.sub(r"^ExecStart=/opt/swarmd/venv/bin/\S+", "ExecStart=/bin/true", unit.read_text(), flags=re.M)
    out = tmp_path / unit.name
    out.write_text(text)
    return out


@pytest.mark.parametrize("unit", [AGENT, ROUTER], ids=lambda p: p.name)
def test_systemd_analyze(unit, tmp_path):
    tool = shutil.which("systemd-analyze")
    if tool is None:
        print(f"check: systemd-analyze not installed; {unit.name} was checked by parsing only (tests above)")
        parse_unit(unit)  # the parse check still runs here
        return
    copy = _runnable_copy(unit, tmp_path)
    proc = subprocess.run([tool, "verify", str(copy)], capture_output=True, text=True, timeout=60)
    print(f"check: systemd-analyze verify {unit.name} (ExecStart -> /bin/true) rc={proc.returncode}")
    assert proc.returncode == 0, proc.stderr
    assert unit.name not in proc.stderr, proc.stderr  # no warnings about our unit
    sec = subprocess.run([tool, "security", "--offline=yes", str(copy)], capture_output=True, text=True, timeout=60)
    match = re.search(r"Overall exposure level for \S+: ([\d.]+)", sec.stdout + sec.stderr)
    if match is None:
        print(f"check: this systemd-analyze has no offline security scoring ({sec.stderr.strip()[:80]})")
        return
    exposure = float(match.group(1))
    print(f"check: systemd-analyze security --offline {unit.name}: exposure {exposure}")
    assert exposure <= 2.5  # "OK" band; the default for an unhardened service is 9.6
