"""Durable campaign records in SQLite (WAL journal, synchronous=FULL).

Tables: campaign, trial, trajectory, event. Every trial row is written up front, status 'planned',
when the campaign is created. A runner marks it 'running' before it starts and writes its result,
its trajectory and its events with status 'done' in ONE transaction. A process killed at any
moment (even SIGKILL, even mid-transaction) leaves each trial either done with all of its rows or
not done with none, so resume re-runs exactly the trials that are not done. Events of a real-robot
trial are also committed as they arrive (attempt-tagged), so a crash keeps what the robots said.
"""

from __future__ import annotations

import json
import os
import socket
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

from swarmd.errors import ConfigError
from swarmd.supervisor.plan import PlannedTrial, plan_trials
from swarmd.supervisor.spec import CampaignSpec, spec_from_dict

DB_SCHEMA_VERSION = 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS campaign (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    spec_json TEXT NOT NULL,
    spec_toml TEXT,
    spec_sha256 TEXT NOT NULL,
    master_seed INTEGER NOT NULL,
    repetitions INTEGER NOT NULL,
    mode TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('planned', 'running', 'done')),
    created_at REAL NOT NULL,
    finished_at REAL,
    host TEXT
);
CREATE TABLE IF NOT EXISTS trial (
    id INTEGER PRIMARY KEY,
    campaign_id INTEGER NOT NULL REFERENCES campaign(id),
    config_key TEXT NOT NULL,
    repetition INTEGER NOT NULL,
    seed INTEGER NOT NULL,
    plume TEXT NOT NULL,
    wind_mps REAL NOT NULL,
    robots INTEGER NOT NULL,
    formation TEXT NOT NULL,
    d1_spec TEXT NOT NULL,
    d1_m REAL NOT NULL,
    params_json TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('planned', 'running', 'done')),
    attempts INTEGER NOT NULL DEFAULT 0,
    last_error TEXT,
    started_at REAL,
    finished_at REAL,
    success INTEGER,
    established INTEGER,
    time_to_formation_s REAL,
    first_detection_s REAL,
    detection_after_formation_s REAL,
    detecting_robot TEXT,
    formation_error REAL,
    formation_error_json TEXT,
    collisions INTEGER,
    dropped_messages INTEGER,
    faults_json TEXT,
    sim_seconds REAL,
    wall_seconds REAL,
    outcome_json TEXT,
    UNIQUE (campaign_id, config_key, repetition)
);
CREATE INDEX IF NOT EXISTS trial_status ON trial (campaign_id, status);
CREATE TABLE IF NOT EXISTS trajectory (
    trial_id INTEGER NOT NULL REFERENCES trial(id),
    tick INTEGER NOT NULL,
    t REAL NOT NULL,
    robot TEXT NOT NULL,
    x REAL NOT NULL, y REAL NOT NULL, theta REAL NOT NULL,
    v REAL, omega REAL,
    gas REAL, detection INTEGER,
    PRIMARY KEY (trial_id, tick, robot)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS event (
    id INTEGER PRIMARY KEY,
    trial_id INTEGER NOT NULL REFERENCES trial(id),
    attempt INTEGER NOT NULL,
    received_at REAL NOT NULL,
    robot TEXT,
    t REAL,
    kind TEXT NOT NULL,
    detail TEXT
);
CREATE INDEX IF NOT EXISTS event_trial ON event (trial_id, attempt);
"""

#: trial columns shown by `swarm trials show --trials` and exported by `export --csv`
TRIAL_COLUMNS = (
    "id", "campaign_id", "config_key", "repetition", "seed", "plume", "wind_mps", "robots",
    "formation", "d1_spec", "d1_m", "status", "attempts", "success", "established",
    "time_to_formation_s", "first_detection_s", "detection_after_formation_s", "detecting_robot",
    "formation_error", "collisions", "dropped_messages", "faults_json", "sim_seconds",
    "wall_seconds", "started_at", "finished_at", "last_error",
)


@dataclass(frozen=True)
class TrialRow:
    """A planned trial as stored: what a runner needs to run it."""

    id: int
    campaign_id: int
    config_key: str
    repetition: int
    seed: int
    plume: str
    wind_mps: float
    robots: int
    formation: str
    d1_spec: str
    d1_m: float
    params: dict
    attempts: int


@dataclass(frozen=True)
class TrialResult:
    """What a runner reports for one trial (see runner.result_from_outcome)."""

    success: bool
    established: bool
    time_to_formation_s: float | None
    first_detection_s: float | None
    detecting_robot: str | None
    formation_error: dict | None
    collisions: int
    dropped_messages: int
    faults: list[str]
    sim_seconds: float | None
    wall_seconds: float
    outcome: dict
    trajectory: list[tuple] = ()  # (tick, t, robot, x, y, theta, v, omega, gas, detection)
    events: list[dict] = ()  # {"robot", "t", "kind", "detail", "received_at"}

    @property
    def detection_after_formation_s(self) -> float | None:
        if self.first_detection_s is None or self.time_to_formation_s is None:
            return None
        return self.first_detection_s - self.time_to_formation_s


def _num(v):
    return None if v is None else float(v)


def _schema_columns() -> dict[str, set[str]]:
    """The columns each table must have for this swarmd to read and write it: _SCHEMA as SQLite
    itself reads it (built in a private in-memory database), not parsed by hand."""
    con = sqlite3.connect(":memory:")
    try:
        con.executescript(_SCHEMA)
        tables = [r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")]
        return {t: {r[1] for r in con.execute(f"PRAGMA table_info({t})")} for t in tables}
    finally:
        con.close()


_COLUMNS = _schema_columns()


_RECOVER = "Keep the file, and try `sqlite3 FILE .recover > dump.sql` on a copy"


def _damaged(path, exc: sqlite3.Error) -> ConfigError:
    """An SQLite error in use as one line naming --db. Damage (SQLITE_CORRUPT and SQLITE_NOTADB, which
    Python raises as a plain DatabaseError) says so; nothing is changed."""
    text = str(exc) or type(exc).__name__
    damaged = "malformed" in text or "not a database" in text or type(exc) is sqlite3.DatabaseError
    if damaged:
        return ConfigError("--db", str(path), f"the database is damaged ({text}); nothing was changed. {_RECOVER}")
    return ConfigError("--db", str(path), f"database error ({text})")


class _Cursor:
    """A cursor whose reads turn SQLite errors into the store's one-line ConfigError."""

    def __init__(self, cursor: sqlite3.Cursor, path):
        self._c, self._path = cursor, path

    @property
    def lastrowid(self):
        return self._c.lastrowid

    def fetchone(self):
        try:
            return self._c.fetchone()
        except sqlite3.Error as exc:
            raise _damaged(self._path, exc) from None

    def fetchall(self):
        try:
            return self._c.fetchall()
        except sqlite3.Error as exc:
            raise _damaged(self._path, exc) from None

    def __iter__(self):
        while True:
            try:
                row = self._c.fetchone()
            except sqlite3.Error as exc:
                raise _damaged(self._path, exc) from None
            if row is None:
                return
            yield row


class _Db:
    """The store's connection: every statement's SQLite error (a damaged page, a file that is not
    a database, a missing column) becomes one ConfigError naming --db; nothing is repaired."""

    def __init__(self, con: sqlite3.Connection, path):
        self.con, self.path = con, path

    def execute(self, sql: str, params=()) -> _Cursor:
        try:
            return _Cursor(self.con.execute(sql, params), self.path)
        except sqlite3.Error as exc:
            raise _damaged(self.path, exc) from None

    def executemany(self, sql: str, rows) -> _Cursor:
        try:
            return _Cursor(self.con.executemany(sql, rows), self.path)
        except sqlite3.Error as exc:
            raise _damaged(self.path, exc) from None

    def executescript(self, script: str) -> None:
        try:
            self.con.executescript(script)
        except sqlite3.Error as exc:
            raise _damaged(self.path, exc) from None

    @property
    def in_transaction(self) -> bool:
        return self.con.in_transaction

    def close(self) -> None:
        self.con.close()


class CampaignStore:
    """One SQLite file holding any number of campaigns.

    Opening checks, before changing anything, that the file is an SQLite database and either
    empty (the schema is then created) or a swarmd results database of this schema version with
    every table and column; a database of another application is refused, never written to.
    Then (unless integrity=False) `check_integrity()` reads every page, so a damaged file is one
    line from every command before it runs, not a failure hours into a campaign (about 3 ms per
    MB: 0.34 s for a 122 MB database of 2 million trajectory rows).
    """

    def __init__(self, path: str | Path, integrity: bool = True):
        self.path = Path(path)
        if self.path.is_dir():
            raise ConfigError("--db", str(path), "is a directory, not an SQLite file")
        if self.path.exists() and not self.path.is_file():
            raise ConfigError("--db", str(path), "is not a regular file")
        try:
            con = sqlite3.connect(str(self.path), timeout=30.0, isolation_level=None)
        except sqlite3.Error as exc:
            raise ConfigError("--db", str(path), f"cannot open ({exc})") from None
        con.row_factory = sqlite3.Row
        self.db = _Db(con, self.path)
        try:
            self._open()
            if integrity:
                self.check_integrity()
        except ConfigError:
            con.close()
            raise

    def _open(self) -> None:
        try:
            tables = {r[0] for r in self.db.con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        except sqlite3.Error as exc:
            raise ConfigError("--db", str(self.path), f"not an SQLite database ({exc}); nothing was changed") from None
        if tables and "meta" not in tables:
            shown = ", ".join(sorted(tables)[:6]) + (", ..." if len(tables) > 6 else "")
            raise ConfigError("--db", str(self.path), f"is an SQLite database of another application (tables: "
                              f"{shown}), not swarmd results; nothing was changed")
        if tables:
            row = self.db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
            version = row[0] if row else None
            if version != str(DB_SCHEMA_VERSION):
                raise ConfigError("--db", str(self.path), f"schema version {version}, this swarmd reads "
                                  f"{DB_SCHEMA_VERSION}; nothing was changed")
            for table, want in _COLUMNS.items():
                have = {r[1] for r in self.db.execute(f"PRAGMA table_info({table})").fetchall()}
                missing = sorted(want - have)
                if missing:
                    raise ConfigError("--db", str(self.path), f"table {table} lacks column {missing[0]} (not the "
                                      "swarmd results schema); nothing was changed")
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.execute("PRAGMA foreign_keys=ON")
        if not tables:
            self.db.executescript(_SCHEMA)
            self.db.execute("INSERT OR IGNORE INTO meta (key, value) VALUES ('schema_version', ?)",
                            (str(DB_SCHEMA_VERSION),))

    def check_integrity(self) -> None:
        """Read every page (PRAGMA quick_check); a damaged database is one ConfigError, unchanged.

        The message says how to get the data out; the file itself is never "repaired" here."""
        rows = self.db.execute("PRAGMA quick_check(100)").fetchall()
        problems = [line.strip() for r in rows if r[0] != "ok" for line in str(r[0]).splitlines()
                    if line.strip() and not line.startswith("***")]
        if problems:
            more = f" and {len(problems) - 1} more" if len(problems) > 1 else ""
            raise ConfigError("--db", str(self.path), f"the database is damaged ({problems[0]}{more}); nothing "
                              f"was changed. {_RECOVER}")

    def close(self) -> None:
        self.db.close()

    def __enter__(self) -> "CampaignStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------ transactions
    def _txn(self):
        store = self

        class _T:
            def __enter__(self_inner):
                store.db.execute("BEGIN IMMEDIATE")
                return store.db

            def __exit__(self_inner, et, ev, tb):
                if et is None:
                    store.db.execute("COMMIT")
                elif store.db.in_transaction:
                    try:
                        store.db.con.execute("ROLLBACK")
                    except sqlite3.Error:
                        pass  # the original error says what went wrong
                return False

        return _T()

    # ------------------------------------------------------------ campaigns
    def create_campaign(self, spec: CampaignSpec, spec_toml: str | None = None) -> int:
        """Insert the campaign and every one of its trials (status 'planned') in one transaction."""
        trials = plan_trials(spec)
        with self._txn() as db:
            cur = db.execute(
                "INSERT INTO campaign (name, spec_json, spec_toml, spec_sha256, master_seed, repetitions,"
                " mode, status, created_at, host) VALUES (?, ?, ?, ?, ?, ?, ?, 'planned', ?, ?)",
                (spec.name, spec.canonical_json(), spec_toml, spec.sha256(), spec.master_seed,
                 spec.repetitions, spec.mode, time.time(), socket.gethostname()),
            )
            cid = int(cur.lastrowid)
            db.executemany(
                "INSERT INTO trial (campaign_id, config_key, repetition, seed, plume, wind_mps, robots,"
                " formation, d1_spec, d1_m, params_json, status) VALUES (?,?,?,?,?,?,?,?,?,?,?,'planned')",
                [_plan_row(cid, t) for t in trials],
            )
        return cid

    def campaigns(self) -> list[sqlite3.Row]:
        return self.db.execute(
            "SELECT c.*, (SELECT COUNT(*) FROM trial t WHERE t.campaign_id = c.id) AS n_trials,"
            " (SELECT COUNT(*) FROM trial t WHERE t.campaign_id = c.id AND t.status = 'done') AS n_done,"
            " (SELECT COALESCE(SUM(t.success), 0) FROM trial t WHERE t.campaign_id = c.id"
            "  AND t.status = 'done') AS n_success FROM campaign c ORDER BY c.id"
        ).fetchall()

    def campaign(self, campaign_id: int | None = None) -> sqlite3.Row:
        """The given campaign, or the latest one."""
        if campaign_id is None:
            row = self.db.execute("SELECT * FROM campaign ORDER BY id DESC LIMIT 1").fetchone()
            if row is None:
                raise ConfigError("--db", str(self.path), "holds no campaign")
        else:
            row = self.db.execute("SELECT * FROM campaign WHERE id = ?", (int(campaign_id),)).fetchone()
            if row is None:
                raise ConfigError("--campaign", campaign_id, f"no such campaign in {self.path}")
        return row

    def unfinished(self) -> list[sqlite3.Row]:
        return self.db.execute("SELECT * FROM campaign WHERE status != 'done' ORDER BY id").fetchall()

    def spec_of(self, campaign_id: int) -> CampaignSpec:
        return spec_from_dict(json.loads(self.campaign(campaign_id)["spec_json"]))

    def set_campaign_status(self, campaign_id: int, status: str) -> None:
        with self._txn() as db:
            db.execute(
                "UPDATE campaign SET status = ?, finished_at = ? WHERE id = ?",
                (status, time.time() if status == "done" else None, campaign_id),
            )

    # ------------------------------------------------------------ trials
    def counts(self, campaign_id: int) -> dict:
        row = self.db.execute(
            "SELECT COUNT(*) AS total, SUM(status = 'done') AS done, "
            "COALESCE(SUM(CASE WHEN status = 'done' THEN success END), 0) AS successes "
            "FROM trial WHERE campaign_id = ?",
            (campaign_id,),
        ).fetchone()
        return {"total": row["total"], "done": row["done"] or 0, "successes": row["successes"] or 0}

    def pending(self, campaign_id: int) -> list[TrialRow]:
        """Trials not done, grouped by robot count (so a runner reuses one swarm), then by id."""
        rows = self.db.execute(
            "SELECT * FROM trial WHERE campaign_id = ? AND status != 'done' ORDER BY robots, id",
            (campaign_id,),
        ).fetchall()
        return [
            TrialRow(r["id"], r["campaign_id"], r["config_key"], r["repetition"], r["seed"], r["plume"],
                     r["wind_mps"], r["robots"], r["formation"], r["d1_spec"], r["d1_m"],
                     json.loads(r["params_json"]), r["attempts"])
            for r in rows
        ]

    def mark_running(self, trial_id: int) -> int:
        """Mark a trial running, count the attempt; returns the attempt number (1-based)."""
        with self._txn() as db:
            row = db.execute("SELECT status, attempts FROM trial WHERE id = ?", (trial_id,)).fetchone()
            if row is None or row["status"] == "done":
                raise ValueError(f"trial {trial_id} is not runnable (status {row and row['status']})")
            db.execute(
                "UPDATE trial SET status = 'running', attempts = attempts + 1, started_at = ? WHERE id = ?",
                (time.time(), trial_id),
            )
            db.execute("UPDATE campaign SET status = 'running' WHERE id = "
                       "(SELECT campaign_id FROM trial WHERE id = ?) AND status = 'planned'", (trial_id,))
        return int(row["attempts"]) + 1

    def mark_failed_attempt(self, trial_id: int, error: str) -> None:
        """The runner could not produce a result: back to 'planned', keep the reason."""
        with self._txn() as db:
            db.execute("UPDATE trial SET status = 'planned', last_error = ? WHERE id = ? AND status != 'done'",
                       (error[:2000], trial_id))

    def add_event(self, trial_id: int, attempt: int, event: dict) -> None:
        """Commit one event as it arrives (hardware mode: nothing said by a robot is lost)."""
        with self._txn() as db:
            db.execute(
                "INSERT INTO event (trial_id, attempt, received_at, robot, t, kind, detail) VALUES (?,?,?,?,?,?,?)",
                (trial_id, attempt, float(event.get("received_at", time.time())), event.get("robot"),
                 _num(event.get("t")), str(event.get("kind", "?")), event.get("detail")),
            )

    def record_result(self, trial_id: int, result: TrialResult, attempt: int | None = None) -> None:
        """Result, trajectory and events of one trial, with status 'done', in one transaction."""
        fe = result.formation_error
        with self._txn() as db:
            row = db.execute("SELECT status, attempts FROM trial WHERE id = ?", (trial_id,)).fetchone()
            if row is None:
                raise ValueError(f"no trial {trial_id}")
            if row["status"] == "done":
                raise ValueError(f"trial {trial_id} is already done")
            db.execute(
                "UPDATE trial SET status = 'done', finished_at = ?, success = ?, established = ?,"
                " time_to_formation_s = ?, first_detection_s = ?, detection_after_formation_s = ?,"
                " detecting_robot = ?, formation_error = ?, formation_error_json = ?, collisions = ?,"
                " dropped_messages = ?, faults_json = ?, sim_seconds = ?, wall_seconds = ?,"
                " outcome_json = ?, last_error = NULL WHERE id = ?",
                (time.time(), int(bool(result.success)), int(bool(result.established)),
                 _num(result.time_to_formation_s), _num(result.first_detection_s),
                 _num(result.detection_after_formation_s), result.detecting_robot,
                 _num(fe.get("error")) if fe else None, json.dumps(fe) if fe is not None else None,
                 int(result.collisions), int(result.dropped_messages), json.dumps(list(result.faults)),
                 _num(result.sim_seconds), float(result.wall_seconds),
                 json.dumps(result.outcome, default=str), trial_id),
            )
            if result.trajectory:
                db.executemany(
                    "INSERT OR REPLACE INTO trajectory (trial_id, tick, t, robot, x, y, theta, v, omega, gas,"
                    " detection) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                    ((trial_id, int(r[0]), float(r[1]), str(r[2]), float(r[3]), float(r[4]), float(r[5]),
                      _num(r[6]), _num(r[7]), _num(r[8]), None if r[9] is None else int(bool(r[9])))
                     for r in result.trajectory),
                )
            if result.events:
                att = attempt if attempt is not None else int(row["attempts"])
                db.executemany(
                    "INSERT INTO event (trial_id, attempt, received_at, robot, t, kind, detail) VALUES (?,?,?,?,?,?,?)",
                    ((trial_id, att, float(e.get("received_at", time.time())), e.get("robot"), _num(e.get("t")),
                      str(e.get("kind", "?")), e.get("detail")) for e in result.events),
                )

    # ------------------------------------------------------------ reading
    def trials(self, campaign_id: int, done_only: bool = False) -> list[sqlite3.Row]:
        q = f"SELECT {', '.join(TRIAL_COLUMNS)} FROM trial WHERE campaign_id = ?"
        if done_only:
            q += " AND status = 'done'"
        return self.db.execute(q + " ORDER BY id", (campaign_id,)).fetchall()

    def trajectory(self, trial_id: int) -> list[sqlite3.Row]:
        return self.db.execute(
            "SELECT tick, t, robot, x, y, theta, v, omega, gas, detection FROM trajectory WHERE trial_id = ? ORDER BY tick, robot",
            (trial_id,),
        ).fetchall()

    def events(self, trial_id: int) -> list[sqlite3.Row]:
        return self.db.execute(
            "SELECT attempt, received_at, robot, t, kind, detail FROM event WHERE trial_id = ? ORDER BY id",
            (trial_id,),
        ).fetchall()

    def iter_trials_for_stats(self, campaign_id: int) -> Iterator[sqlite3.Row]:
        yield from self.db.execute(
            "SELECT config_key, plume, wind_mps, robots, formation, d1_spec, d1_m, success, established, outcome_json"
            " FROM trial"
            " WHERE campaign_id = ? AND status = 'done' ORDER BY id",
            (campaign_id,),
        )


def _plan_row(cid: int, t: PlannedTrial) -> tuple:
    c = t.config
    return (cid, c.key, t.repetition, t.seed, c.plume, c.wind_mps, c.robots, c.formation,
            "law" if c.is_law else f"{float(c.d1_spec):g}", c.d1_m, json.dumps(t.params, sort_keys=True))


class StoreLock:
    """An exclusive advisory lock next to the database: one supervisor writes a campaign at a time."""

    def __init__(self, db_path: str | Path):
        self.path = Path(str(db_path) + ".lock")
        self.fd: int | None = None

    def __enter__(self) -> "StoreLock":
        import fcntl

        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self.fd)
            self.fd = None
            raise ConfigError("--db", str(self.path)[:-5], "another supervisor is running on this database") from None
        os.ftruncate(self.fd, 0)
        os.write(self.fd, f"{os.getpid()}\n".encode())
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            os.close(self.fd)  # closing releases the flock; a killed process releases it too
            self.fd = None


def export_rows(rows: Iterable[sqlite3.Row]) -> tuple[list[str], list[list]]:
    rows = list(rows)
    return list(TRIAL_COLUMNS), [[r[c] for c in TRIAL_COLUMNS] for r in rows]
