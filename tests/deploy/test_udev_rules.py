"""deploy/udev/99-swarmd.rules: parsed and checked rule by rule (udevadm is not always present;
where `udevadm verify` exists it runs too, and the test prints which check ran)."""

from __future__ import annotations

import re
import shutil
import subprocess

from deploy_helpers import REPO

RULES = REPO / "deploy" / "udev" / "99-swarmd.rules"
TOKEN = re.compile(r'\s*([A-Z_]+(?:\{[^}]+\})?)\s*(==|!=|\+=|-=|:=|=)\s*"([^"]*)"\s*(?:,|$)')
MATCH_KEYS = {"ACTION", "SUBSYSTEM", "SUBSYSTEMS", "KERNEL", "DRIVER", "DRIVERS"}
ASSIGN_KEYS = {"SYMLINK", "GROUP", "MODE", "OWNER", "RUN", "TAG"}


def parse_rules(text: str) -> list[list[tuple[str, str, str]]]:
    rules = []
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        tokens, pos = [], 0
        while pos < len(line):
            m = TOKEN.match(line, pos)
            assert m, f"line {n}: cannot parse at {line[pos:]!r}"
            tokens.append(m.groups())
            pos = m.end()
        for key, op, _ in tokens:
            base = key.split("{")[0]
            assert base in MATCH_KEYS | ASSIGN_KEYS | {"ATTRS", "ATTR", "ENV"}, f"line {n}: unknown key {key}"
            if base in ASSIGN_KEYS:
                assert op in ("=", "+=", ":="), f"line {n}: {key} must be assigned, not matched"
        assert any(op in ("==", "!=") for _, op, _ in tokens), f"line {n}: a rule without a match applies to every device"
        rules.append(tokens)
    return rules


def by_symlink(rules) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for tokens in rules:
        d = {k: v for k, _, v in tokens}
        if "SYMLINK" in d:
            out.setdefault(d["SYMLINK"], []).append(d)
    return out


def test_rules_parse_and_name_the_three_devices():
    print("check: parsed 99-swarmd.rules token by token")
    rules = parse_rules(RULES.read_text())
    named = by_symlink(rules)
    assert set(named) == {"swarmd/roomba", "swarmd/urg", "swarmd/gas"}
    for name, entries in named.items():
        for d in entries:
            assert d["SUBSYSTEM"] == "tty", name
            assert re.fullmatch(r"[0-9a-f]{4}", d["ATTRS{idVendor}"]) and re.fullmatch(r"[0-9a-f]{4}", d["ATTRS{idProduct}"])
            assert d["GROUP"] == "dialout" and d["MODE"] == "0660", name
            assert d["ENV{ID_MM_DEVICE_IGNORE}"] == "1", name
    # HARDWARE.md: the URG-04LX-UG01 enumerates as 15d1:0000
    assert [(d["ATTRS{idVendor}"], d["ATTRS{idProduct}"]) for d in named["swarmd/urg"]] == [("15d1", "0000")]


def test_no_two_names_claim_the_same_usb_id():
    ids = {}
    for name, entries in by_symlink(parse_rules(RULES.read_text())).items():
        for d in entries:
            key = (d["ATTRS{idVendor}"], d["ATTRS{idProduct}"], d.get("ATTRS{serial}"))
            assert key not in ids, f"{key} is both {ids[key]} and {name}"
            ids[key] = name


def test_ftdi_latency_timer_rule():
    rules = parse_rules(RULES.read_text())
    latency = [dict((k, v) for k, _, v in t) for t in rules if any(k == "ATTR{latency_timer}" for k, _, _ in t)]
    assert latency == [{"ACTION": "add", "SUBSYSTEM": "usb-serial", "DRIVER": "ftdi_sio", "ATTR{latency_timer}": "1"}]


def test_parser_rejects_broken_rules():
    import pytest

    for bad in ('SUBSYSTEM=="tty", SYMLINK+="x" GROUP="dialout"',  # missing comma
                'SYMLINK+="swarmd/everything"',  # no match key
                'SUBSYSTEM=="tty", GROUP=="dialout"'):  # assignment written as a match
        with pytest.raises(AssertionError):
            parse_rules(bad)


def test_udevadm_verify_when_available():
    tool = shutil.which("udevadm")
    if tool is None:
        print("check: udevadm not installed; the rules were checked by the parser tests only")
        return
    help_text = subprocess.run([tool, "--help"], capture_output=True, text=True).stdout
    if "verify" not in help_text:
        print("check: this udevadm has no 'verify' (systemd < 254); parser tests only")
        return
    proc = subprocess.run([tool, "verify", str(RULES)], capture_output=True, text=True, timeout=60)
    print(f"check: udevadm verify rc={proc.returncode}")
    assert proc.returncode == 0, proc.stdout + proc.stderr
