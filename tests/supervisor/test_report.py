"""Report table, JSON and plots from a real store."""

import json

from PIL import Image

from swarmd.supervisor.records import CampaignStore, TrialResult
from swarmd.supervisor.report import success_table, table_json, write_report
from swarmd.supervisor.spec import load_spec
from swarmd.supervisor.stats import wilson_interval


def _res(success):
    return TrialResult(success=success, established=True, time_to_formation_s=3.0, first_detection_s=8.0 if success else None,
                       detecting_robot="r0" if success else None, formation_error=None, collisions=0,
                       dropped_messages=0, faults=[], sim_seconds=10.0, wall_seconds=1.0, outcome={})


def test_table_json_and_plots(tmp_path, small_spec_path):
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
        assert [(r["formation"], round(r["d1_m"], 2), r["successes"], r["trials"]) for r in rows] == [
            ("line", 0.6, 1, 3), ("line", 0.72, 3, 3), ("hyperball", 0.6, 0, 3), ("hyperball", 0.72, 0, 3)]
        assert set(rows[0]) == {"formation", "d1_m", "robots", "wind_mps", "plume", "trials", "successes",
                                "rate", "ci_low", "ci_high"}
        assert (rows[0]["ci_low"], rows[0]["ci_high"]) == wilson_interval(1, 3)
        out = write_report(store, cid, tmp_path / "report")
    assert len(out["plots"]) == 1
    img = Image.open(out["plots"][0])
    assert img.format == "PNG" and img.size[0] > 600
    assert (tmp_path / "report" / "table.md").read_text().count("| gaussian |") == 4
