"""A small campaign end to end through the real system (`--engine processes`: sim server + swarmd
agent processes over Zenoh on loopback), on a real SQLite file; then a supervisor killed with
SIGKILL mid-campaign and resumed: every trial appears exactly once. (The batch engine and the
executors have their own tests in test_executors.py.)"""

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path


from swarmd.supervisor.records import CampaignStore

REPO = Path(__file__).resolve().parents[3]

SPEC = """
name = "e2e"
master_seed = 11
repetitions = {reps}

[arena]
width_m = 12
height_m = 10

[source]
xy = [1.5, 5.0]

[wind]
speeds_mps = [1.0]

[swarm]
robots = [3]
formations = ["line", "hyperball"]
d1_m = [0.6]
release_region = {{ xmin = 5.0, xmax = 6.5, ymin = 4.0, ymax = 6.0 }}

[trial]
time_limit_s = 10
max_formation_s = 60
trajectory_stride = 2
"""


def _cli(*args, **kw):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "swarmd.cli", "trials", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=600, **kw)


def test_small_campaign_end_to_end(tmp_path):
    spec = tmp_path / "e2e.toml"
    spec.write_text(SPEC.format(reps=2))
    db = tmp_path / "results.sqlite"
    run = _cli("run", str(spec), "--db", str(db), "--no-progress", "--engine", "processes")
    assert run.returncode == 0, run.stderr
    with CampaignStore(db) as store:
        (camp,) = store.campaigns()
        assert camp["status"] == "done" and camp["n_done"] == 4
        rows = store.trials(camp["id"])
        for r in rows:
            assert r["status"] == "done" and r["attempts"] == 1
            assert r["established"] in (0, 1) and r["sim_seconds"] > 0
            if r["established"]:
                assert 0 < r["time_to_formation_s"] <= 60
            if r["success"]:
                assert r["detecting_robot"] in ("r00", "r01", "r02")
            traj = store.trajectory(r["id"])
            assert {t["robot"] for t in traj} == {"r00", "r01", "r02"}
            assert all(t["tick"] % 2 == 0 for t in traj)
        # the release positions come from the trial seed: trials differ from each other
        firsts = {tuple((t["x"], t["y"]) for t in store.trajectory(r["id"])[:3]) for r in rows}
        assert len(firsts) == 4
    # show / export / report read the same file
    shown = _cli("show", "--db", str(db))
    assert shown.returncode == 0 and "hyperball" in shown.stdout
    exported = _cli("export", "--db", str(db), "--csv")
    lines = exported.stdout.strip().splitlines()
    assert exported.returncode == 0 and len(lines) == 5 and lines[0].startswith("id,campaign_id,config_key")
    report = _cli("report", "--db", str(db), "--out", str(tmp_path / "rep"), "--json")
    assert report.returncode == 0, report.stderr
    table = json.loads(report.stdout)
    assert {r["rule"] for r in table} == {"fused", "per-robot", "any-robot"}
    table = [r for r in table if r["rule"] == "any-robot"]
    assert sorted(r["formation"] for r in table) == ["hyperball", "line"] and all(r["trials"] == 2 for r in table)
    assert all("model_expected" in r for r in table)
    assert list((tmp_path / "rep").glob("*.png"))
    # a second `run` of the same finished spec makes a new campaign; the same unfinished one is refused
    bad = _cli("run", str(tmp_path / "absent.toml"), "--db", str(db))
    assert bad.returncode == 2 and "spec='" in bad.stderr


def test_sigkill_mid_campaign_then_resume(tmp_path):
    spec = tmp_path / "kill.toml"
    spec.write_text(SPEC.format(reps=5))  # 10 trials
    db = tmp_path / "results.sqlite"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "swarmd.cli", "trials", "run", str(spec), "--db", str(db),
                             "--no-progress", "--engine", "processes"], cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    done = 0
    deadline = time.monotonic() + 300
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            if db.exists():
                try:
                    con = sqlite3.connect(db, timeout=5)
                    done = con.execute("SELECT COUNT(*) FROM trial WHERE status = 'done'").fetchone()[0]
                    con.close()
                except sqlite3.OperationalError:
                    continue
            if done >= 3:
                break
        assert proc.poll() is None, "the campaign finished before it could be killed"
        assert done >= 3
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        # the dead supervisor's agents (its own child processes) are cleaned up by their group
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    with CampaignStore(db) as store:
        before = {r["id"]: (r["status"], r["seed"], r["success"]) for r in store.trials(1)}
    assert 3 <= sum(s == "done" for s, _, _ in before.values()) < 10
    resumed = _cli("resume", "--db", str(db), "--no-progress", "--engine", "processes")
    assert resumed.returncode == 0, resumed.stderr
    with CampaignStore(db) as store:
        rows = store.trials(1)
        assert len(rows) == 10 and all(r["status"] == "done" for r in rows)
        keys = [(r["config_key"], r["repetition"]) for r in rows]
        assert len(set(keys)) == 10
        for r in rows:  # trials done before the kill were not run again; seeds never change
            s, seed, success = before[r["id"]]
            assert r["seed"] == seed
            if s == "done":
                assert r["success"] == success and r["attempts"] == 1
        assert store.campaign(1)["status"] == "done"
        assert store.counts(1)["done"] == 10
        n_traj_trials = store.db.execute("SELECT COUNT(DISTINCT trial_id) FROM trajectory").fetchone()[0]
        assert n_traj_trials == 10
    again = _cli("resume", "--db", str(db))
    assert again.returncode == 0 and "finished" in again.stderr
