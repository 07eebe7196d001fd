"""How long a campaign takes, and where the time goes.

    python -m bench.campaign_time                      # 4.1.4 at 10 robots: 4 configurations x 20 trials
    python -m bench.campaign_time --repeats 3 --plume filament

Runs the configurations of experiments/paper-4.1.4.toml with 10 robots and the line formation
(D1 = 0.5, 1, 2 m and the law's 1.22 m), each trial through the real system (sim server + 10
swarmd agent processes over Zenoh), and reports: total wall time, launch time, time in trials
(split into the formation phase and the detection minute by the sim-time share), time writing
SQLite, and the sim-time / wall-time ratio. The target of the issue is under 15 minutes.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from swarmd.supervisor.records import CampaignStore
from swarmd.supervisor.runner import SimRunner
from swarmd.supervisor.spec import load_spec, spec_from_dict

REPO = Path(__file__).resolve().parents[1]


def bench_spec(repeats: int, plume: str, robots: int, formation: str):
    spec = load_spec(REPO / "experiments" / "paper-4.1.4.toml")
    data = json.loads(spec.canonical_json())
    data["name"] = f"bench-4.1.4-N{robots}-{formation}-{plume}"
    data["repetitions"] = repeats
    data["plume"]["models"] = [plume]
    data["swarm"]["robots"] = [robots]
    data["swarm"]["formations"] = [formation]
    return spec_from_dict(data)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--plume", default="gaussian", choices=["gaussian", "filament"])
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--formation", default="line", choices=["line", "hyperball"])
    ap.add_argument("--db", help="keep the results in this SQLite file (default: a temporary one)")
    args = ap.parse_args(argv)
    from tqdm import tqdm

    spec = bench_spec(args.repeats, args.plume, args.robots, args.formation)
    tmp = tempfile.TemporaryDirectory()
    db = Path(args.db) if args.db else Path(tmp.name) / "bench.sqlite"
    t_all = time.monotonic()
    store = CampaignStore(db)
    cid = store.create_campaign(spec)
    trials = store.pending(cid)
    runner = SimRunner(spec)
    launch = run_s = db_s = 0.0
    walls, sims, forms = [], [], []
    successes = 0
    with tqdm(total=len(trials), unit="trial") as bar:
        for trial in trials:
            t0 = time.monotonic()
            if runner._swarm is None:
                runner._ensure(trial)
                launch += time.monotonic() - t0
                t0 = time.monotonic()
            attempt = store.mark_running(trial.id)
            result = runner.run(trial, attempt)
            t1 = time.monotonic()
            store.record_result(trial.id, result, attempt)
            t2 = time.monotonic()
            run_s += t1 - t0
            db_s += t2 - t1
            walls.append(t1 - t0)
            sims.append(result.sim_seconds or 0.0)
            forms.append(result.time_to_formation_s if result.time_to_formation_s is not None else float("nan"))
            successes += int(result.success)
            bar.update(1)
            bar.set_postfix_str(f"successes {successes}/{bar.n}")
    runner.close()
    store.close()
    total = time.monotonic() - t_all
    sim_total = sum(sims)
    form_sim = sum(f for f in forms if f == f)
    print(f"\n{spec.name}: {len(trials)} trials ({len(trials) // args.repeats} configurations x {args.repeats})")
    print(f"  total wall            {total:8.1f} s  ({total / 60:.1f} min; target < 15 min for 80 trials)")
    print(f"  launch (server+agents){launch:8.1f} s  (once; agents reused across trials)")
    print(f"  in trials             {run_s:8.1f} s  = {run_s / len(trials):.2f} s/trial "
          f"(median {statistics.median(walls):.2f}, max {max(walls):.2f})")
    print(f"    sim time simulated  {sim_total:8.1f} s  -> {sim_total / run_s:.1f}x real time")
    print(f"    of which formation  {form_sim / sim_total * 100:7.1f} %  of sim time "
          f"(median time to formation {statistics.median([f for f in forms if f == f] or [float('nan')]):.1f} s)")
    print(f"  SQLite writes         {db_s:8.2f} s  ({db_s / len(trials) * 1000:.0f} ms/trial, trajectory included)")
    print(f"  other (plan, open)    {total - launch - run_s - db_s:8.2f} s")
    print(f"  successes             {successes}/{len(trials)}")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
