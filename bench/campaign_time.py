"""How long the paper's campaigns take on the batch engine, with the processes engine beside it.

    python -m bench.campaign_time                         # both specs at the paper's counts
    python -m bench.campaign_time --spec 4.2.3 --sample 6

Runs experiments/paper-4.1.4.toml at 20 trials per configuration (640 trials) and
experiments/paper-4.2.3.toml at 15 (720) on the batch engine with the default local executor
(one worker process per core), recording into a temporary SQLite file exactly as `swarm trials
run` does, and reports the wall time (targets: under 5 and under 3 minutes on a 2-core machine).
Then it runs `--sample` trials of each spec through the processes engine (real swarmd agents
over Zenoh, one trial at a time) and reports their mean wall time per trial, the whole campaign
that implies, and the ratio.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from swarmd.supervisor.campaign import execute_batches
from swarmd.supervisor.executors import make_executor
from swarmd.supervisor.records import CampaignStore
from swarmd.supervisor.runner import SimRunner
from swarmd.supervisor.spec import load_spec

REPO = Path(__file__).resolve().parents[1]
SPECS = {"4.1.4": ("paper-4.1.4.toml", 20), "4.2.3": ("paper-4.2.3.toml", 15)}


def batch_campaign(name: str, executor: str) -> dict:
    path, reps = SPECS[name]
    spec = load_spec(REPO / "experiments" / path).with_repetitions(reps)
    with tempfile.TemporaryDirectory() as d, CampaignStore(Path(d) / "b.sqlite") as store:
        cid = store.create_campaign(spec)
        ex = make_executor(executor)
        t0 = time.monotonic()
        try:
            counts = execute_batches(store, cid, spec, ex, progress=True)
        finally:
            ex.close()
        wall = time.monotonic() - t0
        sim_s = store.db.execute("SELECT SUM(sim_seconds) FROM trial WHERE campaign_id = ?", (cid,)).fetchone()[0]
    return {"spec": name, "engine": "batch", "executor": executor, "trials": counts["total"], "done": counts["done"],
            "successes": counts["successes"], "wall_s": round(wall, 1), "minutes": round(wall / 60, 2),
            "sim_s": round(sim_s or 0.0), "sim_x_real_time": round((sim_s or 0.0) / wall)}


def processes_sample(name: str, sample: int) -> dict:
    path, reps = SPECS[name]
    spec = load_spec(REPO / "experiments" / path).with_repetitions(reps)
    with tempfile.TemporaryDirectory() as d, CampaignStore(Path(d) / "p.sqlite") as store:
        cid = store.create_campaign(spec)
        pending = store.pending(cid)
        step = max(1, len(pending) // sample)
        chosen = pending[::step][:sample]
        runner = SimRunner(spec)
        walls, sims = [], []
        t0 = time.monotonic()
        try:
            for trial in chosen:
                t1 = time.monotonic()
                result = runner.run(trial, 1)
                walls.append(time.monotonic() - t1)
                sims.append(result.sim_seconds or 0.0)
        finally:
            runner.close()
        total = time.monotonic() - t0
    per_trial = total / len(chosen)
    return {"spec": name, "engine": "processes", "sampled_trials": len(chosen), "wall_s": round(total, 1),
            "s_per_trial": round(per_trial, 2), "campaign_estimate_minutes": round(per_trial * len(pending) / 60, 1),
            "sim_x_real_time": round(sum(sims) / sum(walls), 1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", choices=list(SPECS), nargs="+", default=list(SPECS))
    ap.add_argument("--executor", default="local")
    ap.add_argument("--sample", type=int, default=6, help="trials per spec on the processes engine (0: skip)")
    args = ap.parse_args(argv)
    rows = []
    for name in args.spec:
        b = batch_campaign(name, args.executor)
        print(json.dumps(b), flush=True)
        rows.append(b)
        if args.sample:
            p = processes_sample(name, args.sample)
            p["ratio_vs_batch"] = round(p["campaign_estimate_minutes"] / b["minutes"], 1)
            print(json.dumps(p), flush=True)
            rows.append(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
