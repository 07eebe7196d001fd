"""SQLite records: plan up front, one transaction per result, nothing half-written after SIGKILL."""

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarmd.errors import ConfigError
from swarmd.supervisor.records import CampaignStore, StoreLock, TrialResult
from swarmd.supervisor.spec import load_spec

HERE = Path(__file__).resolve().parent
ROWS = 4000


def _result(success=True, traj=()):
    return TrialResult(success=success, established=True, time_to_formation_s=5.0, first_detection_s=30.0,
                       detecting_robot="r2", formation_error={"error": 0.05, "gap_rel_error": 0.02},
                       collisions=1, dropped_messages=3, faults=["r1: stale"], sim_seconds=65.0,
                       wall_seconds=2.5, outcome={"x": 1}, trajectory=list(traj))


def test_campaign_planned_up_front_and_results_once(tmp_path, small_spec_path):
    spec = load_spec(small_spec_path)
    db = tmp_path / "r.sqlite"
    with CampaignStore(db) as store:
        cid = store.create_campaign(spec, small_spec_path.read_text())
        assert store.counts(cid) == {"total": 12, "done": 0, "successes": 0}
        first = store.pending(cid)[0]
        assert first.params["release_region"] == [4.0, 5.5, 4.0, 6.0]  # no release box: the whole region
        attempt = store.mark_running(first.id)
        assert attempt == 1
        store.record_result(first.id, _result(traj=[(0, 0.0, "r1", 1.0, 2.0, 0.1, 0.2, 0.0, 0.0, False)]))
        with pytest.raises(ValueError, match="already done"):
            store.record_result(first.id, _result())
        with pytest.raises(ValueError):
            store.mark_running(first.id)
        assert store.counts(cid) == {"total": 12, "done": 1, "successes": 1}
        assert len(store.pending(cid)) == 11
        row = store.trials(cid)[0]
        assert row["detection_after_formation_s"] == 25.0 and row["detecting_robot"] == "r2"
        assert row["formation_error"] == 0.05 and row["collisions"] == 1 and row["dropped_messages"] == 3
        assert [tuple(r) for r in store.trajectory(first.id)] == [(0, 0.0, "r1", 1.0, 2.0, 0.1, 0.2, 0.0, 0.0, 0)]
        # the stored spec round-trips
        assert store.spec_of(cid) == spec
    # a second connection sees it all (durable, not in some cache)
    con = sqlite3.connect(db)
    assert con.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert con.execute("SELECT COUNT(*) FROM trial WHERE status='done'").fetchone()[0] == 1


def test_not_a_database(tmp_path):
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not sqlite at all" * 100)
    with pytest.raises(ConfigError) as info:
        CampaignStore(junk)
    assert info.value.field == "--db"


def test_lock_refuses_a_second_supervisor(tmp_path):
    db = tmp_path / "r.sqlite"
    with StoreLock(db):
        with pytest.raises(ConfigError, match="another supervisor"):
            with StoreLock(db):
                pass
    with StoreLock(db):  # released
        pass


def test_sigkill_mid_write_leaves_no_half_trial(tmp_path, small_spec_text):
    spec_path = tmp_path / "s.toml"
    spec_path.write_text(small_spec_text.replace("repetitions = 3", "repetitions = 50"))
    db = tmp_path / "k.sqlite"
    with CampaignStore(db) as store:
        cid = store.create_campaign(load_spec(spec_path))
        total = store.counts(cid)["total"]
    env = dict(os.environ, PYTHONPATH=str(HERE.parents[2]))
    for kill_after in (0.35, 0.6, 0.9):
        proc = subprocess.Popen([sys.executable, str(HERE / "_writer.py"), str(db), str(cid)],
                                stdout=subprocess.PIPE, env=env)
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(kill_after)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        with CampaignStore(db) as store:
            counts = store.counts(cid)
            # every done trial has all its rows; every other trial has none
            per_trial = dict(store.db.execute(
                "SELECT t.id, COUNT(j.tick) FROM trial t LEFT JOIN trajectory j ON j.trial_id = t.id"
                " WHERE t.campaign_id = ? GROUP BY t.id", (cid,)).fetchall())
            status = dict(store.db.execute("SELECT id, status FROM trial WHERE campaign_id = ?", (cid,)).fetchall())
        assert 0 < counts["done"] < total, counts
        for tid, n in per_trial.items():
            assert n == (ROWS if status[tid] == "done" else 0), (tid, status[tid], n)
    # finishing in process: each remaining trial exactly once
    sys.path.insert(0, str(HERE))
    from _writer import result_for

    with CampaignStore(db) as store:
        for trial in store.pending(cid):
            store.record_result(trial.id, result_for(trial.id), store.mark_running(trial.id))
        assert store.counts(cid)["done"] == total
        assert store.db.execute("SELECT COUNT(*) FROM trajectory").fetchone()[0] == total * ROWS
        rows = store.db.execute("SELECT config_key, repetition, COUNT(*) FROM trial GROUP BY 1, 2").fetchall()
        assert all(r[2] == 1 for r in rows) and len(rows) == total
