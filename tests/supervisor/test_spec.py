"""A malformed campaign spec names the bad field (dotted path) and its value."""

import tomllib
from pathlib import Path

import pytest

from swarmd.errors import ConfigError
from swarmd.supervisor.plan import configurations, plan_trials, world_overrides
from swarmd.supervisor.spec import load_spec, spec_from_dict

REPO = Path(__file__).resolve().parents[2]


def _bad(small_spec_text, edit):
    data = tomllib.loads(small_spec_text)
    edit(data)
    with pytest.raises(ConfigError) as info:
        spec_from_dict(data)
    return info.value


@pytest.mark.parametrize(
    "edit, field, value",
    [
        (lambda d: d["swarm"].__setitem__("d1_m", [0.5, -1]), "swarm.d1_m[1]", -1),
        (lambda d: d["swarm"].__setitem__("d1_m", [0.5, "lwa"]), "swarm.d1_m[1]", "lwa"),
        (lambda d: d["swarm"]["release_region"].__setitem__("xmax", 1.0), "swarm.release_region.xmax", 1.0),
        (lambda d: d["swarm"].__setitem__("formations", ["ring"]), "swarm.formations[0]", "ring"),
        (lambda d: d["swarm"].__setitem__("robots", [3, 0]), "swarm.robots[1]", 0),
        (lambda d: d["wind"].__setitem__("speeds_mps", [0.5, -2.0]), "wind.speeds_mps[1]", -2.0),
        (lambda d: d["wind"].__setitem__("stability", "G"), "wind.stability", "G"),
        (lambda d: d["trial"].__setitem__("time_limit_s", 0), "trial.time_limit_s", 0),
        (lambda d: d["trial"].__setitem__("success", "always"), "trial.success", "always"),
        (lambda d: d["source"].__setitem__("xy", [50.0, 1.0]), "source.xy", [50.0, 1.0]),
        (lambda d: d["plume"].__setitem__("models", ["smoke"]), "plume.models[0]", "smoke"),
        (lambda d: d.__setitem__("colour", "red"), "colour", "red"),
        (lambda d: d.pop("master_seed"), "master_seed", None),
        (lambda d: d.__setitem__("master_seed", -3), "master_seed", -3),
        (lambda d: d.__setitem__("mode", "hardware"), "hardware", None),
        (lambda d: d["swarm"].__setitem__("law", "/no/such/law.json"), "swarm.law", "/no/such/law.json"),
    ],
)
def test_bad_field_is_named(small_spec_text, edit, field, value):
    err = _bad(small_spec_text, edit)
    assert err.field == field
    assert err.value == value
    assert str(err).startswith(f"{field}=")


def test_bad_toml_and_missing_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("name = 'x'\n[swarm\n")
    with pytest.raises(ConfigError, match="not valid TOML") as info:
        load_spec(p)
    assert info.value.field == "spec"
    with pytest.raises(ConfigError, match="no such file"):
        load_spec(tmp_path / "absent.toml")


def test_plan_is_the_product_and_law_resolves(small_spec_path):
    spec = load_spec(small_spec_path)
    configs = configurations(spec)
    assert [c.key for c in configs] == [
        "gaussian/U1/N3/line/D1=0.6", "gaussian/U1/N3/line/D1=law",
        "gaussian/U1/N3/hyperball/D1=0.6", "gaussian/U1/N3/hyperball/D1=law",
    ]
    law = [c for c in configs if c.is_law][0]
    assert law.d1_m == pytest.approx(0.7187, abs=1e-3)  # eq 9 at 1 m/s: the paper's 0.71 m
    assert law.controller_d1 is None
    trials = plan_trials(spec)
    assert len(trials) == 12
    w = world_overrides(spec, configs[0])
    assert w["plume"] == {"model": "gaussian", "source_xy": [1.5, 5.0], "release_gps": 0.01, "stability": "E-F"}
    assert w["wind"]["speed_mps"] == 1.0 and w["arena"]["width_m"] == 12


def test_repeats_override(small_spec_path):
    spec = load_spec(small_spec_path).with_repetitions(1)
    assert len(plan_trials(spec)) == 4
    with pytest.raises(ConfigError) as info:
        load_spec(small_spec_path).with_repetitions(0)
    assert info.value.field == "--repeats"


@pytest.mark.parametrize("name", ["paper-4.1.4.toml", "paper-4.2.3.toml"])
def test_shipped_experiments_load(name):
    spec = load_spec(REPO / "experiments" / name)
    assert len(plan_trials(spec)) >= 1
