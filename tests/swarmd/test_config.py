"""Agent config: a bad field is named, with its value, in one line."""

import subprocess
import sys

import pytest

from swarmd.config import load_config, load_config_dict
from swarmd.errors import ConfigError

BASE = {"robot_id": "r01", "swarm_id": "lab"}


@pytest.mark.parametrize(
    "data, field, value",
    [
        ({**BASE, "control": {"mu1": -1}}, "control.mu1", -1),
        ({**BASE, "robot_id": "r/1"}, "robot_id", "r/1"),
        ({**BASE, "agent": {"rate_hz": 0}}, "agent.rate_hz", 0),
        ({**BASE, "agent": {"rate": 10}}, "agent.rate", 10),
        ({**BASE, "zenoh": {"connect": ["127.0.0.1:7447"]}}, "zenoh.connect", ["127.0.0.1:7447"]),
        ({**BASE, "zenoh": {"mode": "server"}}, "zenoh.mode", "server"),
        ({**BASE, "control": {"n_obs": 3}}, "control.n_obs", 3),
        ({**BASE, "law": {"name": "/nonexistent/law.json"}}, "law.name", "/nonexistent/law.json"),
        ({"swarm_id": "lab"}, "robot_id", None),
        ({**BASE, "agent": {"cell_m": 0.5}}, "agent.cell_m", 0.5),  # smaller than Delta_d
        ({**BASE, "agent": {"cell_m": 0}}, "agent.cell_m", 0),
    ],
)
def test_bad_field_named(data, field, value):
    with pytest.raises(ConfigError) as e:
        load_config_dict(data)
    assert e.value.field == field
    assert e.value.value == value


def test_defaults_are_valid():
    cfg = load_config_dict(dict(BASE))
    assert cfg.driver["kind"] == "sim"
    assert cfg.agent.rate_hz == 10
    p = cfg.control_params()
    assert p.mu1 == 2 and p.mu2 == 1 and p.eta == 0.2 and p.lam == 0.1 and p.v_max_mps == 0.1


def test_swarmd_cli_names_the_field(tmp_path):
    bad = tmp_path / "robot.toml"
    bad.write_text('robot_id = "r01"\n[control]\nd2_factor = 3.0\n')
    r = subprocess.run([sys.executable, "-m", "swarmd.cli.agent_main", "--config", str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "control.d2_factor" in lines[0] and "3.0" in lines[0]


def test_check_mode_accepts_good_config(tmp_path):
    good = tmp_path / "robot.toml"
    good.write_text('robot_id = "r01"\nswarm_id = "lab"\n[driver]\nkind = "sim"\n')
    r = subprocess.run([sys.executable, "-m", "swarmd.cli.agent_main", "--config", str(good), "--check"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert load_config(good).robot_id == "r01"


def test_unreadable_and_invalid_toml(tmp_path):
    with pytest.raises(ConfigError) as e:
        load_config(tmp_path / "missing.toml")
    assert e.value.field == "--config"
    broken = tmp_path / "broken.toml"
    broken.write_text("robot_id = \n")
    with pytest.raises(ConfigError) as e:
        load_config(broken)
    assert "not valid TOML" in str(e.value)
