"""Damaged, foreign and non-SQLite databases: one line from every `swarm trials` command, exit
status 2, and the file is left exactly as it was (nothing is "repaired" by deleting)."""

from __future__ import annotations

import hashlib
import sqlite3
import subprocess
import sys

import pytest

from swarmd.errors import ConfigError
from swarmd.supervisor.records import CampaignStore, TrialResult
from swarmd.supervisor.spec import load_spec


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _swarm(*args):
    r = subprocess.run([sys.executable, "-m", "swarmd.cli", *args], capture_output=True, text=True, timeout=60)
    return r.returncode, r.stdout, r.stderr


def _commands(db, spec, tmp_path) -> list[list[str]]:
    d = str(db)
    return [
        ["trials", "show", "--db", d],
        ["trials", "show", "--db", d, "--list"],
        ["trials", "show", "--db", d, "--trials"],
        ["trials", "export", "--db", d],
        ["trials", "export", "--db", d, "--trajectory", "1"],
        ["trials", "report", "--db", d, "--json"],
        ["trials", "report", "--db", d, "--out", str(tmp_path / "report")],
        ["trials", "resume", "--db", d, "--no-progress"],
        ["trials", "run", str(spec), "--db", d, "--no-progress"],
    ]


def _filled_db(tmp_path, spec_path):
    """A real results database: one campaign, 12 planned trials, 3 done with 2000 trajectory rows each."""
    db = tmp_path / "results.sqlite"
    spec = load_spec(spec_path)
    with CampaignStore(db) as store:
        cid = store.create_campaign(spec, spec_path.read_text())
        for trial in store.pending(cid)[:3]:
            attempt = store.mark_running(trial.id)
            traj = [(t, 0.1 * t, f"r{k}", 1.0 + t, 2.0, 0.0, 0.1, 0.0, 0.5, False) for t in range(1000) for k in (1, 2)]
            store.record_result(trial.id, TrialResult(
                success=True, established=True, time_to_formation_s=5.0, first_detection_s=9.0,
                detecting_robot="r1", formation_error={"error": 0.1}, collisions=0, dropped_messages=0,
                faults=[], sim_seconds=30.0, wall_seconds=1.0, outcome={}, trajectory=traj), attempt)
    assert not (tmp_path / "results.sqlite-wal").exists() or (tmp_path / "results.sqlite-wal").stat().st_size == 0
    return db


def _corrupt(db, fraction_from=0.3, fraction_to=0.6):
    """Overwrite a stretch of pages in the middle of the file with garbage (a disk that lied)."""
    data = bytearray(db.read_bytes())
    page = 4096
    lo = int(len(data) * fraction_from) // page * page
    hi = int(len(data) * fraction_to) // page * page
    for i in range(lo, hi):
        data[i] = (i * 131 + 7) % 251
    db.write_bytes(bytes(data))


def test_every_command_on_a_damaged_database(tmp_path, small_spec_path):
    db = _filled_db(tmp_path, small_spec_path)
    _corrupt(db)
    before = _digest(db)
    for cmd in _commands(db, small_spec_path, tmp_path):
        rc, out, err = _swarm(*cmd)
        assert rc == 2, (cmd, rc, out, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1, (cmd, err)
        assert f"--db='{db}': the database is damaged (" in lines[0], lines[0]
        assert "nothing was changed" in lines[0] and "Traceback" not in err
        assert _digest(db) == before, cmd
    assert not (tmp_path / "report").exists()


def test_damage_found_mid_use_is_one_line_too(tmp_path, small_spec_path):
    db = _filled_db(tmp_path, small_spec_path)
    _corrupt(db)
    before = _digest(db)
    store = CampaignStore(db, integrity=False)  # the schema pages are intact: it opens without a full read
    with store, pytest.raises(ConfigError) as info:
        for trial in store.trials(1):
            store.trajectory(trial["id"])
    assert info.value.field == "--db" and "the database is damaged" in info.value.reason
    assert _digest(db) == before


def test_another_applications_database_is_never_written(tmp_path, small_spec_path):
    db = tmp_path / "photos.sqlite"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE album (id INTEGER PRIMARY KEY, title TEXT)")
    con.execute("INSERT INTO album (title) VALUES ('holidays')")
    con.commit()
    con.close()
    before = _digest(db)
    for cmd in (["trials", "show", "--db", str(db)], ["trials", "run", str(small_spec_path), "--db", str(db)]):
        rc, out, err = _swarm(*cmd)
        assert rc == 2, err
        assert err.strip().splitlines() == [
            f"swarm trials: error: --db='{db}': is an SQLite database of another application (tables: album), "
            "not swarmd results; nothing was changed"]
    assert _digest(db) == before
    assert sqlite3.connect(db).execute("PRAGMA journal_mode").fetchone()[0] == "delete"  # not switched to WAL


def test_other_schema_version_and_missing_column(tmp_path):
    db = tmp_path / "r.sqlite"
    with CampaignStore(db):
        pass
    con = sqlite3.connect(db)
    con.execute("UPDATE meta SET value = '7' WHERE key = 'schema_version'")
    con.commit()
    con.close()
    rc, out, err = _swarm("trials", "show", "--db", str(db))
    assert rc == 2 and err.strip().splitlines() == [
        f"swarm trials: error: --db='{db}': schema version 7, this swarmd reads 1; nothing was changed"]
    con = sqlite3.connect(db)
    con.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
    con.execute("ALTER TABLE event DROP COLUMN detail")
    con.commit()
    con.close()
    rc, out, err = _swarm("trials", "show", "--db", str(db))
    assert rc == 2 and "table event lacks column detail (not the swarmd results schema)" in err


def test_a_file_that_is_not_sqlite(tmp_path, small_spec_path):
    junk = tmp_path / "notes.sqlite"
    junk.write_text("shopping list\n" * 300)
    before = _digest(junk)
    for cmd in (["trials", "show", "--db", str(junk)], ["trials", "resume", "--db", str(junk)]):
        rc, out, err = _swarm(*cmd)
        assert rc == 2
        lines = err.strip().splitlines()
        assert len(lines) == 1 and f"--db='{junk}': not an SQLite database (file is not a database)" in lines[0]
    assert _digest(junk) == before
