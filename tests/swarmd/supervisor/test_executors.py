"""Campaigns on the batch engine and its executors: local worker processes and a real Dask
cluster (a LocalCluster on loopback). The supervisor alone writes SQLite; killed mid-campaign and
resumed (on the cluster), every trial is recorded exactly once; a worker that dies loses nothing."""

import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from swarmd.errors import ConfigError
from swarmd.supervisor.campaign import execute_batches
from swarmd.supervisor.executors import DaskExecutor, LocalExecutor, parse_executor
from swarmd.supervisor.records import CampaignStore
from swarmd.supervisor.spec import spec_from_dict

REPO = Path(__file__).resolve().parents[3]

SPEC = """
name = "batched"
master_seed = 5
repetitions = {reps}

[arena]
width_m = 10
height_m = 8

[source]
xy = [1.0, 4.0]

[wind]
speeds_mps = [1.0]

[swarm]
robots = [3]
formations = ["line", "hyperball"]
d1_m = [0.6, 0.8]
release_region = {{ xmin = 4.0, xmax = 5.5, ymin = 3.0, ymax = 5.0 }}

[trial]
time_limit_s = 10
max_formation_s = 40
trajectory_stride = 5
"""


def _cli(*args, timeout=300):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "swarmd.cli", "trials", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                     host="127.0.0.1", scheduler_port=0, silence_logs=40)
    yield c
    c.close()


def _done(db: Path) -> int:
    try:
        con = sqlite3.connect(db, timeout=5)
        try:
            return con.execute("SELECT COUNT(*) FROM trial WHERE status = 'done'").fetchone()[0]
        finally:
            con.close()
    except sqlite3.OperationalError:
        return 0


def _check_exactly_once(db: Path, total: int) -> None:
    with CampaignStore(db) as store:
        rows = store.trials(1)
        assert len(rows) == total and all(r["status"] == "done" for r in rows)
        assert len({(r["config_key"], r["repetition"]) for r in rows}) == total
        assert store.campaign(1)["status"] == "done"
        n = store.db.execute("SELECT COUNT(*), COUNT(DISTINCT trial_id) FROM trajectory WHERE tick = 0").fetchone()
        assert n[0] == 3 * total and n[1] == total  # one trajectory per trial, never two


def test_campaign_on_dask_killed_and_resumed_records_every_trial_once(tmp_path, cluster):
    spec = tmp_path / "c.toml"
    spec.write_text(SPEC.format(reps=3))  # 4 configurations x 3 = 12 trials
    db = tmp_path / "r.sqlite"
    executor = f"dask:{cluster.scheduler_address}"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "swarmd.cli", "trials", "run", str(spec), "--db", str(db),
                             "--no-progress", "--executor", executor], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None and _done(db) < 3:
        time.sleep(0.1)
    assert proc.poll() is None, "the campaign finished before it could be killed: " + proc.stderr.read().decode()
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    with CampaignStore(db) as store:
        before = {r["id"]: (r["status"], r["seed"], r["success"]) for r in store.trials(1)}
    assert 3 <= sum(s == "done" for s, _, _ in before.values()) < 12
    resumed = _cli("resume", "--db", str(db), "--no-progress", "--executor", executor)
    assert resumed.returncode == 0, resumed.stderr
    _check_exactly_once(db, 12)
    with CampaignStore(db) as store:
        for r in store.trials(1):  # results from before the kill kept; seeds never change
            status, seed, success = before[r["id"]]
            assert r["seed"] == seed
            if status == "done":
                assert r["success"] == success and r["attempts"] == 1


def test_a_dask_worker_that_dies_loses_no_result(tmp_path, cluster):
    spec = spec_from_dict(__import__("tomllib").loads(SPEC.format(reps=2)))
    db = tmp_path / "w.sqlite"
    ex = DaskExecutor(cluster.scheduler_address)
    pids = list(ex.client.run(os.getpid).values())

    def kill_one_worker():
        time.sleep(1.0)  # the configurations are running by now
        os.kill(pids[0], signal.SIGKILL)

    try:
        with CampaignStore(db) as store:
            cid = store.create_campaign(spec)
            killer = threading.Thread(target=kill_one_worker)
            killer.start()
            counts = execute_batches(store, cid, spec, ex, progress=False, max_attempts=3)
            killer.join()
            assert counts["done"] == counts["total"] == 8, counts
    finally:
        ex.close()
    _check_exactly_once(db, 8)


def test_local_executor_and_limit_sample_every_configuration(tmp_path):
    spec = tmp_path / "c.toml"
    spec.write_text(SPEC.format(reps=3))
    db = tmp_path / "l.sqlite"
    r = _cli("run", str(spec), "--db", str(db), "--no-progress", "--executor", "local:2", "--limit", "4")
    assert r.returncode == 0, r.stderr
    with CampaignStore(db) as store:
        done = [x for x in store.trials(1) if x["status"] == "done"]
        assert len(done) == 4 and len({x["config_key"] for x in done}) == 4  # one of each, not the first 4
    r = _cli("resume", "--db", str(db), "--no-progress", "--executor", "local:2")
    assert r.returncode == 0, r.stderr
    _check_exactly_once(db, 12)


@pytest.mark.parametrize("text, ok", [("local", True), ("local:3", True), ("dask:tcp://10.0.0.5:8786", True),
                                      ("local:0", False), ("dask:10.0.0.5", False), ("ray", False)])
def test_executor_names_are_checked(text, ok):
    if ok:
        parse_executor(text)
    else:
        with pytest.raises(ConfigError) as e:
            parse_executor(text)
        assert e.value.field == "--executor"


def test_bad_engine_and_executor_give_one_line(tmp_path):
    spec = tmp_path / "c.toml"
    spec.write_text(SPEC.format(reps=1))
    for args, needle in ((["--engine", "warp"], "--engine"), (["--executor", "ray"], "--executor='ray'"),
                         (["--engine", "processes", "--executor", "local:2"], "--executor='local:2'")):
        r = _cli("run", str(spec), "--db", str(tmp_path / "x.sqlite"), *args)
        assert r.returncode == 2 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    t0 = time.monotonic()
    r = _cli("run", str(spec), "--db", str(tmp_path / "y.sqlite"), "--executor", "dask:tcp://127.0.0.1:9")
    assert r.returncode == 2 and "Dask scheduler" in r.stderr, r.stderr
    assert time.monotonic() - t0 < 60


def test_local_executor_is_a_process_pool():
    ex = LocalExecutor(1)
    try:
        assert ex.submit(os.getpid).result(timeout=60) != os.getpid()
    finally:
        ex.close()
