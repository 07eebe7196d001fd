"""Law files: every bad one is one ConfigError naming the config field, the file, and the law's own
field and value, through the API and `swarmd --check` (exit status 2); the campaign spec's
swarm.law is tested with the other spec checks (tests/swarmd/supervisor/test_spec_deep.py)."""

import json
import os
import subprocess
import sys

import pytest

from swarmd.config import load_config_dict
from swarmd.errors import ConfigError
from swarmd.law import EQ9, SpacingLaw

GOOD = {"a": 2.28, "b": 2.3, "c": -0.03, "d": 0.52}


def _cli(*args, timeout=60):
    r = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=timeout)
    return r.returncode, r.stdout, r.stderr


def _law_file(tmp_path, text: str | bytes):
    p = tmp_path / "law.json"
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text, inner",
    [
        (json.dumps({**GOOD, "a": "2.28"}), "a='2.28': must be a finite number, not str"),
        (json.dumps({**GOOD, "b": [2.3]}), "b=[2.3]: must be a finite number, not list"),
        (json.dumps({**GOOD, "c": {"x": 1}}), "c={'x': 1}: must be a finite number, not dict"),
        (json.dumps({**GOOD, "d": True}), "d=True: must be a finite number, not bool"),
        (json.dumps({**GOOD, "b": -1000}), "b=-1000.0: a*exp(-b*U) + c*U + d overflows at U = 15 m/s"),
        (json.dumps({**GOOD, "a": 1e300, "b": -1.0}), "D1=3.269e+306: the law gives D1 above 1000 m"),
        ('{"a": NaN, "b": 2.3, "c": -0.03, "d": 0.52}', "a=nan: must be a finite number"),
        ('{"a": 2.28, "b": 2.3, "c": -0.03, "d": Infinity}', "d=inf: must be a finite number"),
        ('{"a": 2.28, "b": 2.3, "c": -0.03, "d": 1e999}', "d=inf: must be a finite number"),
        ('{"a": 2.28, "b": 2.3, "c": -0.03, "d": 1' + "0" * 400 + "}", "d=1000"),
        (json.dumps({**GOOD, "c": -0.5}), "D1=-6.98: the law gives D1 <= 0 at U = 15 m/s"),
        (json.dumps({**GOOD, "wind_max_mps": "15"}), "wind_max_mps='15': must be a finite number, not str"),
        (json.dumps({**GOOD, "wind_max_mps": 1e9}), "wind_max_mps=1000000000.0: must be above wind_min_mps"),
        (json.dumps({**GOOD, "wind_min_mps": -1}), "wind_min_mps=-1: must be in [0, 100) m/s"),
        (json.dumps({**GOOD, "mse_m2": "small"}), "mse_m2='small': must be a finite number, not str"),
        (json.dumps({**GOOD, "meta": []}), "meta=[]: must be a JSON object"),
        (json.dumps({**GOOD, "source": 5}), "source=5: must be a string"),
        (json.dumps({**GOOD, "colour": "red"}), "colour='red': unknown field"),
        (json.dumps({k: v for k, v in GOOD.items() if k != "d"}), "d=None: missing coefficient"),
        (json.dumps({**GOOD, "schema": "other/1"}), "schema='other/1': expected 'swarmd.spacing-law/1'"),
        ("[1, 2]", "law=[1, 2]: a spacing law must be a JSON object"),
        ('{"a": 2.28,', "not valid JSON"),
        (b'{"a": 2.28\xff}', "is not UTF-8 text (invalid byte at offset 10)"),
    ],
)
def test_bad_law_file_is_one_line_naming_field_and_value(tmp_path, text, inner):
    path = _law_file(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config_dict({"robot_id": "r01", "law": {"name": str(path)}})
    err = info.value
    assert err.field == "law.name" and err.value == str(path)
    assert inner in err.reason, err.reason
    assert "\n" not in str(err)


@pytest.mark.parametrize("target, reason", [
    ("/dev/zero", "is a character device, not a regular file"),
    ("DIR", "is a directory, not a file"),
    ("FIFO", "is a FIFO, not a regular file"),
    ("MISSING", "no such file"),
])
def test_law_that_is_not_a_file_is_refused_by_swarmd_check(tmp_path, target, reason):
    if target == "DIR":
        target = str(tmp_path)
    elif target == "FIFO":
        target = str(tmp_path / "law.fifo")
        os.mkfifo(target)
    elif target == "MISSING":
        target = str(tmp_path / "missing.json")
    cfg = tmp_path / "robot.toml"
    cfg.write_text(f'robot_id = "r01"\n[law]\nname = "{target}"\n')
    rc, out, err = _cli("swarmd.cli.agent_main", "--config", str(cfg), "--check", timeout=30)
    assert rc == 2, (out, err)
    lines = err.strip().splitlines()
    assert lines == [f"swarmd: error: law.name={target!r}: {reason}"], err


def test_overflowing_law_by_swarmd_check(tmp_path):
    path = _law_file(tmp_path, json.dumps({**GOOD, "b": -1000}))
    cfg = tmp_path / "robot.toml"
    cfg.write_text(f'robot_id = "r01"\n[law]\nname = "{path}"\n')
    rc, out, err = _cli("swarmd.cli.agent_main", "--config", str(cfg), "--check")
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert f"law.name='{path}': b=-1000.0: a*exp(-b*U) + c*U + d overflows at U = 15 m/s" in err


def test_a_good_law_file_round_trips_and_checks_ok(tmp_path):
    path = tmp_path / "law.json"
    SpacingLaw(a=2.0, b=2.0, c=-0.02, d=0.5, source="test").save(path)
    law = SpacingLaw.load(path)
    assert law.d1(1.0) == pytest.approx(2.0 * 2.718281828 ** -2 - 0.02 + 0.5, rel=1e-6)
    cfg = tmp_path / "robot.toml"
    cfg.write_text(f'robot_id = "r01"\n[law]\nname = "{path}"\n')
    rc, out, err = _cli("swarmd.cli.agent_main", "--config", str(cfg), "--check")
    assert rc == 0, err
    assert f"files checked: law.name={path}" in out


def test_d1_outside_the_fitted_range_never_overflows():
    growing = SpacingLaw(a=0.1, b=-0.5, c=0.0, d=0.5, wind_min_mps=0.0, wind_max_mps=5.0).check()
    with pytest.raises(ConfigError) as info:
        growing.d1(5000.0)  # extrapolated far outside its range: a ConfigError, not OverflowError
    assert info.value.field == "wind_speed_mps" and "overflows" in info.value.reason
    assert EQ9.d1(1e300) < 0  # eq 9 turns negative at high wind (the controller clamps U first)
