"""Every shipped Zenoh JSON5 config and the example robot config load, and say what the docs say."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import zenoh

from swarmd.zenoh_config import to_zenoh_config

from deploy_helpers import REPO, ZENOH_DIR

CONFIGS = sorted(ZENOH_DIR.glob("*.json5"))


def get(cfg, key):
    return json.loads(cfg.get_json(key))


def test_the_expected_configs_are_shipped():
    assert {p.name for p in CONFIGS} == {
        "peer-multicast.json5", "router.json5", "client.json5", "router-secure.json5",
        "router-tls.json5", "client-tls.json5", "router-mtls.json5", "client-mtls.json5"}


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_config_loads_and_is_safe(path):
    cfg = zenoh.Config.from_file(str(path))
    mode = get(cfg, "mode")
    assert mode in ("peer", "client", "router")
    assert mode == path.name.split("-")[0].removesuffix(".json5")  # peer-*, router*, client*
    multicast = get(cfg, "scouting/multicast")
    # multicast scouting is either off or pinned to one named interface, never "auto"/every interface
    if multicast["enabled"]:
        assert multicast["interface"] not in (None, "", "auto"), path.name
    else:
        assert multicast["enabled"] is False
    # a lost robot is noticed within about 2 s
    assert get(cfg, "transport/link/tx/lease") == 2000
    assert get(cfg, "transport/link/tx/keep_alive") == 4
    endpoints = get(cfg, "listen/endpoints") if mode != "client" else get(cfg, "connect/endpoints")
    assert endpoints, path.name
    if "tls" in path.name:
        assert all(e.startswith("tls/") for e in endpoints)
        tls = get(cfg, "transport/link/tls")
        assert tls["root_ca_certificate"] == "/etc/swarmd/tls/ca.pem"
        assert bool(tls.get("enable_mtls")) == ("mtls" in path.name)


SHIPPED_ACL = {
    "router-secure.json5": ["--credentials", "/etc/swarmd/zenoh/credentials.txt"],
    "router-mtls.json5": ["--mtls"],
}


@pytest.mark.parametrize("name", sorted(SHIPPED_ACL))
def test_shipped_acl_configs_are_what_swarm_acl_writes(name, tmp_path):
    """One copy of the rules: the shipped files are `swarm acl` output (regenerate, never hand-edit)."""
    from swarmd.cli.main import main

    out = tmp_path / name
    rc = main(["acl", "--robots", "robot01,robot02,robot03", "--localisation", "localisation",
               *SHIPPED_ACL[name], "--out", str(out)])
    assert rc == 0
    assert (ZENOH_DIR / name).read_text() == out.read_text()


def test_secure_router_rules_cover_the_keys_of_the_protocol():
    from swarmd import keys

    cfg = zenoh.Config.from_file(str(ZENOH_DIR / "router-secure.json5"))
    acl = get(cfg, "access_control")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    subject_of = {u: s["id"] for s in acl["subjects"] for u in s["usernames"]}
    policies = {s: set(p["rules"]) for p in acl["policies"] for s in p["subjects"]}

    def allowed(user, message, key, flow="ingress"):
        for rid in policies[subject_of[user]]:
            r = rules[rid]
            if message in r["messages"] and flow in r["flows"] and any(
                    zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in r["key_exprs"]):
                return True
        return False

    s = "lab"
    for r, other in (("robot01", "robot02"), ("robot03", "robot01")):
        for key in (keys.state(s, r), keys.event(s, r), keys.status(s, r), keys.ack(s, r)):
            assert allowed(r, "put", key) and not allowed(other, "put", key)
            assert not allowed("supervisor", "put", key) and not allowed("observer", "put", key)
        assert allowed(r, "liveliness_token", keys.liveliness(s, r))
        assert not allowed(other, "liveliness_token", keys.liveliness(s, r))
    for key in (keys.control(s), keys.robot_control(s, "robot01"), keys.wind(s), keys.heartbeat(s),
                keys.pose_fix(s, "robot01")):
        assert allowed("supervisor", "put", key)
        assert not allowed("robot01", "put", key) and not allowed("observer", "put", key)
    assert allowed("localisation", "put", keys.pose_fix(s, "robot02"))
    assert not allowed("localisation", "put", keys.control(s))
    for user in ("robot01", "supervisor", "observer", "localisation"):
        assert allowed(user, "declare_subscriber", keys.state_all(s))
        assert allowed(user, "liveliness_query", keys.liveliness_all(s))
        assert allowed(user, "put", keys.status(s, "robot01"), flow="egress")  # statuses reach the supervisor
    # the mTLS router applies the same rules, to certificate common names
    mtls = get(zenoh.Config.from_file(str(ZENOH_DIR / "router-mtls.json5")), "access_control")
    assert mtls["rules"] == acl["rules"] and mtls["policies"] == acl["policies"]
    assert [s_["cert_common_names"] for s_ in mtls["subjects"]] == [s_["usernames"] for s_ in acl["subjects"]]


def test_credentials_example_is_user_colon_password_and_matches_the_subjects():
    lines = (ZENOH_DIR / "credentials.example.txt").read_text().splitlines()
    users = [line.split(":", 1)[0] for line in lines]
    assert all(re.fullmatch(r"[A-Za-z0-9_-]+:CHANGE-ME-\S+", line) for line in lines)
    acl = get(zenoh.Config.from_file(str(ZENOH_DIR / "router-secure.json5")), "access_control")
    named = {u for s in acl["subjects"] for u in s["usernames"]}
    assert set(users) == named


def test_robot_example_config_validates_with_the_agent_and_driver_models():
    from drivers.hardware import validate_config
    from swarmd.config import load_config

    example = REPO / "deploy" / "robot.example.toml"
    cfg = load_config(example)
    hw = validate_config(cfg.driver)
    rules = (REPO / "deploy/udev/99-swarmd.rules").read_text()
    for port in (hw.roomba.port, hw.urg.port, hw.gas.port):  # the udev names
        assert f'SYMLINK+="{port.removeprefix("/dev/")}"' in rules
    assert cfg.agent.watchdog is True and cfg.agent.autostart is False
    # the [zenoh] config_file is one of ours; with it pointed at the repo copy it builds a session config
    assert Path(cfg.zenoh.config_file).name in {p.name for p in CONFIGS}
    local = cfg.zenoh.model_copy(update={"config_file": str(ZENOH_DIR / Path(cfg.zenoh.config_file).name)})
    zcfg = to_zenoh_config(local)
    assert get(zcfg, "scouting/multicast/interface") == cfg.zenoh.multicast_interface
    assert get(zcfg, "transport/link/tx/lease") == 2000
