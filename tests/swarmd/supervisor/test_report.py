"""Report tables (one row per configuration and rule, the model beside the measurement), pooled
comparisons with their tests, and plots, from a real store."""

import json
import tomllib

import numpy as np
import pytest
from PIL import Image

from sim.config import WorldConfig
from sim.trial import score_virtual_sources
from swarmd.control import formations
from swarmd.rules import RULES
from swarmd.supervisor.expect import expected, prediction
from swarmd.supervisor.plan import configurations, world_overrides
from swarmd.supervisor.records import CampaignStore, TrialResult
from swarmd.supervisor.report import comparisons, success_table, table_json, write_report
from swarmd.supervisor.spec import load_spec, spec_from_dict
from swarmd.supervisor.stats import difference_interval, fisher_p, wilson_interval


def _res(success, rules=None, virtual=None, established=True):
    outcome = {}
    if rules is not None:
        outcome["rules"] = rules
    if virtual is not None:
        outcome["virtual"] = {"rates": virtual}
    return TrialResult(success=success, established=established, time_to_formation_s=3.0 if established else None,
                       first_detection_s=8.0 if success else None, detecting_robot="r0" if success else None,
                       formation_error=None, collisions=0, dropped_messages=0, faults=[], sim_seconds=10.0,
                       wall_seconds=1.0, outcome=outcome)


def test_old_records_give_the_any_robot_rule(tmp_path, small_spec_path):
    spec = load_spec(small_spec_path)
    with CampaignStore(tmp_path / "r.sqlite") as store:
        cid = store.create_campaign(spec)
        # successes: line/0.6 -> 1 of 3, line/law -> 3 of 3, hyperball/* -> 0 of 3
        wins = {"gaussian/U1/N3/line/D1=0.6": {0}, "gaussian/U1/N3/line/D1=law": {0, 1, 2}}
        for t in store.pending(cid):
            store.mark_running(t.id)
            store.record_result(t.id, _res(t.repetition in wins.get(t.config_key, set())))
        table = success_table(store.iter_trials_for_stats(cid))
        rows = json.loads(table_json(table))
        assert [(r["formation"], round(r["d1_m"], 2), r["rule"], r["successes"], r["trials"]) for r in rows] == [
            ("line", 0.6, "any-robot", 1, 3), ("line", 0.72, "any-robot", 3, 3),
            ("hyperball", 0.6, "any-robot", 0, 3), ("hyperball", 0.72, "any-robot", 0, 3)]
        assert set(rows[0]) == {"formation", "d1_m", "robots", "wind_mps", "plume", "rule", "trials", "successes",
                                "rate", "ci_low", "ci_high", "virtual_rate", "virtual_ci_low", "virtual_ci_high",
                                "model_expected", "established"}
        assert (rows[0]["ci_low"], rows[0]["ci_high"]) == wilson_interval(1, 3)
        assert rows[0]["model_expected"] is None  # no source region: no prediction
        out = write_report(store, cid, tmp_path / "report")
    assert len(out["plots"]) == 1
    img = Image.open(out["plots"][0])
    assert img.format == "PNG" and img.size[0] > 600
    assert (tmp_path / "report" / "table.md").read_text().count("| gaussian |") == 4
    assert (tmp_path / "report" / "comparisons.md").exists()


def _region_spec(small_spec_text, formations_=("line", "hyperball", "staggered")):
    data = tomllib.loads(small_spec_text)
    data["swarm"].pop("release_region")
    data["swarm"]["formations"] = list(formations_)
    data["swarm"]["d1_m"] = [0.6, 1.0]
    data["swarm"]["release_box_m"] = 1.0
    data["swarm"]["formation_control"] = {"staggered": {"delta_d_factor": 6.0}}
    data["swarm"]["source_region"] = {"upwind_m": [-3.0, 8.0], "crosswind_m": [-2.5, 2.5]}
    data["arena"] = {"width_m": 20.0, "height_m": 12.0}
    data["source"]["xy"] = [5.0, 6.0]
    data["trial"]["success"] = "fused"
    return spec_from_dict(data)


def test_rows_per_rule_with_the_models_prediction_and_virtual_rates(tmp_path, small_spec_text):
    spec = _region_spec(small_spec_text)
    with CampaignStore(tmp_path / "r.sqlite") as store:
        cid = store.create_campaign(spec)
        for t in store.pending(cid):
            store.mark_running(t.id)
            win = t.formation == "line" and t.repetition == 0
            store.record_result(t.id, _res(win, {"fused": win, "per-robot": False, "any-robot": True},
                                           {"fused": 0.2 + 0.01 * t.repetition, "per-robot": 0.1, "any-robot": 0.5}))
        table = success_table(store.iter_trials_for_stats(cid), spec=store.spec_of(cid))
    assert len(table) == 2 * 3 * len(RULES)
    line_fused = next(r for r in table if r["formation"] == "line" and r["rule"] == "fused" and r["d1_m"] == 0.6)
    config = next(c for c in configurations(spec) if c.key == "gaussian/U1/N3/line/D1=0.6")
    assert line_fused["model_expected"] == pytest.approx(expected(spec, config)["fused"])
    assert 0 < line_fused["model_expected"] < 1
    assert line_fused["successes"] == 1 and line_fused["virtual_rate"] == pytest.approx(0.21)
    assert line_fused["virtual_ci_low"] < 0.21 < line_fused["virtual_ci_high"]
    # every formation of the table gets its panel, in the formations table's order
    out = tmp_path / "plots"
    from swarmd.supervisor.report import plot_success

    (png,) = plot_success(table, out)
    assert Image.open(png).size[0] > 3 * 400


def test_model_prediction_equals_virtual_sources_scored_on_the_ideal_formation(small_spec_text):
    """The report's model_expected (swarmd.science.coverage on a 0.1 m grid) and the recorder's
    virtual sources (eq 2 of the simulated Gaussian plume) agree on the ideal layout."""
    spec = _region_spec(small_spec_text)
    for config in configurations(spec):
        pred = prediction(spec, config)
        cfg = WorldConfig.model_validate(world_overrides(spec, config))
        anchor = np.array([10.0, 6.0])
        pos = anchor + pred.positions  # wind along +x: along = x, across = y
        v = score_virtual_sources(cfg, {"anchor": list(anchor), "upwind_m": [-3.0, 8.0], "crosswind_m": [-2.5, 2.5],
                                        "spacing_m": 0.1}, pos[None], int(spec.trial.time_limit_s / cfg.dt), 0.35)
        model = expected(spec, config)
        for rule in RULES:
            assert v["rates"][rule] == pytest.approx(model[rule], abs=0.012), (config.key, rule)


def test_pooled_comparisons_with_a_test_of_the_difference():
    def row(formation, d1, plume, robots, k, n, rule="fused", scores=()):
        return {"formation": formation, "d1_m": d1, "plume": plume, "robots": robots, "rule": rule, "successes": k,
                "trials": n, "d1_is_law": False, "virtual_scores": list(scores)}

    table = [row("line", 1.0, "gaussian", 5, 14, 20, scores=[0.3] * 10 + [0.32] * 10),
             row("line", 2.0, "gaussian", 5, 16, 20, scores=[0.31] * 20),
             row("hyperball", 1.0, "gaussian", 5, 5, 20, scores=[0.2] * 10 + [0.21] * 10),
             row("hyperball", 2.0, "gaussian", 5, 6, 20, scores=[0.22] * 20)]
    comp = comparisons(table)
    everything = next(c for c in comp if c["pooled"] == "all")
    assert (everything["a"], everything["b"], everything["successes_a"], everything["trials_a"],
            everything["successes_b"], everything["trials_b"]) == ("line", "hyperball", 30, 40, 11, 40)
    assert (everything["difference"], everything["ci_low"], everything["ci_high"]) == pytest.approx(
        difference_interval(30, 40, 11, 40))
    assert everything["p_value"] == pytest.approx(fisher_p(30, 40, 11, 40)) and everything["p_value"] < 1e-3
    assert everything["virtual_difference"] == pytest.approx(0.31 - 0.2125) and everything["virtual_p_value"] < 1e-6
    by_d1 = [c for c in comp if c["pooled"] == "D1"]
    assert [(c["group"], c["successes_a"], c["successes_b"]) for c in by_d1] == [("D1=1.00", 14, 5), ("D1=2.00", 16, 6)]


def test_newcombe_interval_matches_the_published_example():
    # Newcombe (1998), Table II, example (a): 56/70 vs 48/80 -> 0.2000, method 10: 0.0524 to 0.3339
    d, lo, hi = difference_interval(56, 70, 48, 80)
    assert (round(d, 4), round(lo, 4), round(hi, 4)) == (0.2, 0.0524, 0.3339)


def test_hardcoded_panels_are_gone():
    """The plots take their formations from the table (and order them as the formations table does)."""
    from swarmd.supervisor import report

    assert formations.names().index("staggered") == 2
    rows = [{"formation": f, "d1_m": 1.0, "robots": 3, "wind_mps": 1.0, "plume": "gaussian", "rule": "fused",
             "trials": 4, "successes": 1, "rate": 0.25, "ci_low": 0.05, "ci_high": 0.7, "virtual_rate": None,
             "virtual_ci_low": None, "virtual_ci_high": None, "model_expected": 0.3, "established": 4,
             "d1_is_law": False, "virtual_scores": []} for f in ("staggered", "line")]
    import matplotlib

    matplotlib.use("Agg")
    titles = []
    real = report._plot_group

    def spy(table, title, out, law_d1=None):
        titles.extend(sorted({r["formation"] for r in table}))
        return real(table, title, out, law_d1)

    report._plot_group = spy
    try:
        report.plot_success(rows, "/tmp/_swarmd_panels_test")
    finally:
        report._plot_group = real
    assert titles == ["line", "staggered"]


def test_hyperball_layout_is_where_its_own_forces_settle():
    from swarmd.control import ControlParams, swarm_formation_forces
    from swarmd.control.metrics import nearest_neighbour_metrics
    from swarmd.law import EQ9
    from swarmd.supervisor.expect import layout

    assert formations.get("hyperball").layout is None  # relaxed, not drawn
    for n, nn in ((3, 1.0), (5, 0.873), (10, 0.737)):
        pos = layout("hyperball", n, 1.0)
        assert nearest_neighbour_metrics(pos, 1.0)["nn_mean_m"] == pytest.approx(nn, abs=2e-3)
        f = swarm_formation_forces(pos, [1.0, 0.0], ControlParams(formation="hyperball", d1_m=1.0), EQ9)
        assert np.abs(f).max() < 5e-3 and np.allclose(pos.mean(axis=0), 0.0)
