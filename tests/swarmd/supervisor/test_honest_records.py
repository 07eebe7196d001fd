"""Honest records: agents SIGKILLed at random during a campaign on the real system (`--engine
processes`); every recorded trial ran with exactly the robots its configuration names and lost
none on the way (a swarm missing an agent is relaunched, a trial that lost one is rerun)."""

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from swarmd.supervisor.records import CampaignStore

REPO = Path(__file__).resolve().parents[3]

SPEC = """
name = "honest"
master_seed = 3
repetitions = 4

[arena]
width_m = 10
height_m = 8

[source]
xy = [1.0, 4.0]

[wind]
speeds_mps = [1.0]

[swarm]
robots = [3]
formations = ["line"]
d1_m = [0.7]
release_region = { xmin = 4.0, xmax = 5.2, ymin = 3.2, ymax = 4.8 }

[trial]
time_limit_s = 8
max_formation_s = 30
trajectory_stride = 5
"""


def _agents_of(parent: int) -> list[int]:
    """PIDs of the swarmd agent processes whose parent is `parent`."""
    out = []
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            stat = Path(f"/proc/{d}/stat").read_text()
            cmd = Path(f"/proc/{d}/cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == parent and "swarmd.cli.agent_main" in cmd:
            out.append(int(d))
    return out


def test_agents_killed_at_random_never_make_a_wrong_record(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC)
    db = tmp_path / "r.sqlite"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "swarmd.cli", "trials", "run", str(spec), "--db", str(db),
                             "--no-progress", "--engine", "processes"], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    killed = []
    stop = threading.Event()

    def killer():
        rng = random.Random(1)
        while not stop.wait(rng.uniform(2.0, 5.0)) and len(killed) < 3:
            pids = _agents_of(proc.pid)
            if pids:
                pid = rng.choice(pids)
                try:
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                except ProcessLookupError:
                    pass

    th = threading.Thread(target=killer, daemon=True)
    th.start()
    try:
        _out, err = proc.communicate(timeout=400)
    finally:
        stop.set()
        th.join(5)
        if proc.poll() is None:
            proc.kill()
    assert killed, "no agent was killed"
    # a trial whose robot died is retried; if both attempts lose one, it stays pending: resume
    if proc.returncode != 0:
        r = subprocess.run([sys.executable, "-m", "swarmd.cli", "trials", "resume", "--db", str(db), "--no-progress",
                            "--engine", "processes"], cwd=REPO, env=env, capture_output=True, text=True, timeout=400)
        assert r.returncode == 0, r.stderr
    with CampaignStore(db) as store:
        rows = store.trials(1)
        assert len(rows) == 4 and all(r["status"] == "done" for r in rows), [r["last_error"] for r in rows]
        for r in rows:
            outcome = json.loads(store.db.execute("SELECT outcome_json FROM trial WHERE id = ?", (r["id"],)).fetchone()[0])
            assert r["robots"] == 3 and outcome["robots"] == 3, outcome
            assert outcome["robot_ids"] == ["r00", "r01", "r02"]
            assert outcome["lost_robots"] == []
            traj = store.trajectory(r["id"])
            assert {t["robot"] for t in traj} == {"r00", "r01", "r02"}
            ticks = {}
            for t in traj:
                ticks.setdefault(t["tick"], set()).add(t["robot"])
            assert all(len(v) == 3 for v in ticks.values())  # every robot at every recorded tick
