"""CLI manners: progress bars only on a terminal (one helper makes every bar), every listing has
--json, `swarm ... | head` ends quietly (tests/swarmd/cli/test_ls.py has the live case)."""

from __future__ import annotations

import ast
import json
import os
import pty
import select
import subprocess

from swarmd.progress import bars_wanted, progress_bar

from console_helpers import REPO, run_swarm, swarm_cmd

SPEC = """
name = "manners"
master_seed = 3
repetitions = 2

[arena]
width_m = 12
height_m = 10

[source]
xy = [1.5, 5.0]

[wind]
speeds_mps = [1.0, 2.0]

[swarm]
robots = [3]
formations = ["line"]
d1_m = [0.6]
release_region = { xmin = 5.0, xmax = 6.5, ymin = 4.0, ymax = 6.0 }
"""


def test_a_bar_is_drawn_on_a_terminal_and_nowhere_else(monkeypatch):
    monkeypatch.delenv("SWARM_PROGRESS", raising=False)
    master, slave = pty.openpty()
    with os.fdopen(slave, "w") as tty:
        assert bars_wanted(tty)
        with progress_bar(range(50), file=tty, desc="work", mininterval=0) as bar:
            for _ in bar:
                pass
        tty.flush()
        chunks = []
        while select.select([master], [], [], 0.5)[0]:  # everything the bar wrote (the pty hands it over in pieces)
            chunks.append(os.read(master, 65536))
        drawn = b"".join(chunks).decode()
    os.close(master)
    assert "work" in drawn and "50/50" in drawn
    r, w = os.pipe()
    with os.fdopen(w, "w") as pipe:
        assert not bars_wanted(pipe)
        bar = progress_bar(total=10, file=pipe, desc="quiet")
        for _ in progress_bar(range(3), file=pipe):
            bar.update(1)
            bar.set_postfix_str("still accepted")
        bar.close()
    with os.fdopen(r) as f:
        assert f.read() == ""
    monkeypatch.setenv("SWARM_PROGRESS", "1")
    assert bars_wanted(open(os.devnull, "w"))
    monkeypatch.setenv("SWARM_PROGRESS", "0")
    master, slave = pty.openpty()
    with os.fdopen(slave, "w") as tty:
        assert not bars_wanted(tty)
    os.close(master)


def test_every_progress_bar_is_made_by_the_one_helper():
    """No module but swarmd/progress.py imports tqdm (so no bar floods a log)."""
    offenders = []
    for top in ("swarmd", "sim", "drivers", "bench"):
        for path in (REPO / top).rglob("*.py"):
            if path == REPO / "swarmd" / "progress.py":
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                         else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                if any(n == "tqdm" or n.startswith("tqdm.") for n in names):
                    offenders.append(str(path.relative_to(REPO)))
    assert offenders == []


def test_trials_listings_have_json(tmp_path):
    from swarmd.supervisor.records import CampaignStore
    from swarmd.supervisor.spec import load_spec

    spec_path = tmp_path / "manners.toml"
    spec_path.write_text(SPEC)
    plan = run_swarm("trials", "check", str(spec_path), "--json")
    assert plan.returncode == 0, plan.stderr
    doc = json.loads(plan.stdout)
    assert doc["trials"] == 4 and len(doc["configurations"]) == 2 and doc["name"] == "manners"

    db = tmp_path / "r.sqlite"
    with CampaignStore(db) as store:
        cid = store.create_campaign(load_spec(spec_path), SPEC)
    listed = json.loads(run_swarm("trials", "show", "--db", str(db), "--list", "--json").stdout)
    (row,) = listed["rows"]
    assert (row["id"], row["name"], row["done"], row["successes"]) == (cid, "manners", "0/4", 0)
    trials = json.loads(run_swarm("trials", "show", "--db", str(db), "--trials", "--json").stdout)
    assert trials["campaign"] == cid and trials["total"] == 4 and len(trials["rows"]) == 4
    assert {r["status"] for r in trials["rows"]} == {"planned"}
    table = json.loads(run_swarm("trials", "show", "--db", str(db), "--json").stdout)
    assert table["done"] == 0 and isinstance(table["rows"], list)


def test_help_into_a_closed_pipe_is_quiet():
    """A reader that leaves at once: no BrokenPipeError traceback, whichever write meets it."""
    cmd = " ".join(swarm_cmd() + ["trials", "show", "--help"])
    for _ in range(3):
        proc = subprocess.run(["bash", "-c", f"{cmd} | true"], capture_output=True, text=True, timeout=60)
        assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr
