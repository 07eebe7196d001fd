"""A malformed campaign spec names the bad field (dotted path) and its value."""

import tomllib
from pathlib import Path

import pytest

from swarmd.errors import ConfigError
from swarmd.supervisor.plan import configurations, plan_trials, world_overrides
from swarmd.supervisor.spec import load_spec, spec_from_dict

REPO = Path(__file__).resolve().parents[3]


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


# ---------------------------------------------------------------- rules, bodies, source regions (issue 11)


def _source_region(d):
    d["swarm"].pop("release_region")
    d["swarm"]["release_box_m"] = 1.0
    d["swarm"]["source_region"] = {"upwind_m": [0.0, 4.0], "crosswind_m": [-2.0, 2.0]}


@pytest.mark.parametrize(
    "edit, field, value, words",
    [
        (lambda d: d["trial"].__setitem__("success", "majority"), "trial.success", "majority", "fused, per-robot"),
        (lambda d: d["trial"].__setitem__("s_th", 1.5), "trial.s_th", 1.5, "less than 1"),
        (lambda d: d["swarm"].__setitem__("d1_m", [0.6, 0.15]), "swarm.d1_m[1]", 0.15, "diameter 0.2 m"),
        (lambda d: (d.__setitem__("world", {"robot": {"radius_m": 0.17}}), d["swarm"].__setitem__("d1_m", [0.3])),
         "swarm.d1_m[0]", 0.3, "diameter 0.34 m"),
        (lambda d: (_source_region(d), d["swarm"]["source_region"].__setitem__("upwind_m", [0.0, 30.0])),
         "swarm.source_region", {"upwind_m": [0.0, 30.0], "crosswind_m": [-2.0, 2.0]}, "outside the arena"),
        (lambda d: (_source_region(d), d["swarm"]["source_region"].__setitem__("crosswind_m", [2.0, -2.0])),
         "swarm.source_region.crosswind_m", [2.0, -2.0], "lo < hi"),
        (lambda d: (_source_region(d), d["swarm"].pop("release_box_m")), "swarm.source_region",
         {"upwind_m": [0.0, 4.0], "crosswind_m": [-2.0, 2.0]}, "release_box_m"),
        (lambda d: d["swarm"].pop("release_region"), "swarm.release_region", None, "source_region"),
        (lambda d: d["swarm"].__setitem__("formations", ["line", "line"]), "swarm.formations",
         ["line", "line"], "distinct"),
        (lambda d: d["swarm"].__setitem__("formation_control", {"ring": {}}), "swarm.formation_control.ring",
         "ring", "not a formation"),
        (lambda d: d["trial"].__setitem__("established", {"rule": "quiet"}), "trial.established.rule", "quiet",
         "shape"),
    ],
)
def test_bad_rules_bodies_and_regions_are_one_line(small_spec_text, edit, field, value, words):
    err = _bad(small_spec_text, edit)
    assert (err.field, err.value) == (field, value), str(err)
    assert words in err.reason and "\n" not in str(err)


def test_the_law_d1_below_the_body_is_refused(small_spec_text):
    # eq 9 at 15 m/s gives 0.07 m
    err = _bad(small_spec_text, lambda d: d["wind"].__setitem__("speeds_mps", [15.0]))
    assert err.field == "swarm.d1_m[1]" and err.value == "law" and "0.07 m at 15 m/s" in err.reason


def test_staggered_needs_the_range_it_asks_for(small_spec_text):
    data = tomllib.loads(small_spec_text)
    data["swarm"]["formations"] = ["line", "staggered"]
    with pytest.raises(ConfigError) as e:
        spec_from_dict(data)
    assert e.value.field == "swarm.formation_control.staggered.delta_d_factor" and e.value.value == 2.5
    assert "need Delta_d >=" in e.value.reason
    data["swarm"]["formation_control"] = {"staggered": {"delta_d_factor": 6.0}}
    spec = spec_from_dict(data)
    t = next(t for t in plan_trials(spec) if t.config.formation == "staggered")
    assert t.params["formation_control"] == {"delta_d_factor": 6.0}


def test_source_region_places_the_release_and_plans_virtual_sources(small_spec_text):
    data = tomllib.loads(small_spec_text)
    _source_region(data)
    spec = spec_from_dict(data)
    for t in plan_trials(spec):
        d, c = t.params["source_offset_planned_m"]
        assert 0.0 <= d <= 4.0 and -2.0 <= c <= 2.0
        x0, x1, y0, y1 = t.params["release_region"]
        # the source (1.5, 5) lies d upwind and c to the left (+y for a wind along +x) of the box centre
        assert ((x0 + x1) / 2 - d, (y0 + y1) / 2 + c) == pytest.approx((1.5, 5.0))
        assert x1 - x0 == pytest.approx(1.0)
        v = t.params["virtual_sources"]
        assert v["anchor"] == pytest.approx([(x0 + x1) / 2, (y0 + y1) / 2]) and v["upwind_m"] == [0.0, 4.0]
        assert t.params["rule"] == "any-robot" and t.params["s_th"] == 0.35


def test_the_footprint_check_refuses_a_region_that_clips_a_formation(small_spec_text):
    from swarmd.supervisor.expect import campaign_footprint, check_source_region
    from swarmd.supervisor.runner import check_worlds

    data = tomllib.loads(small_spec_text)
    _source_region(data)
    data["arena"] = {"width_m": 20, "height_m": 12}
    data["source"]["xy"] = [2.0, 6.0]
    spec = spec_from_dict(data)
    with pytest.raises(ConfigError) as e:
        check_worlds(spec)
    assert e.value.field == "swarm.source_region" and "footprint" in e.value.reason
    fp = campaign_footprint(spec)
    data["swarm"]["source_region"] = {"upwind_m": [fp[0] - 0.1, fp[1] + 0.1], "crosswind_m": [fp[2] - 0.1, fp[3] + 0.1]}
    check_source_region(spec_from_dict(data))
