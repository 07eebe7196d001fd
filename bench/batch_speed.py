"""One world of N robots on the batch engine, and the processes engine beside it.

    python -m bench.batch_speed                         # 10, 100, 1000, 10000 robots
    python -m bench.batch_speed --robots 1000 --seconds 60 --processes 10 100

The world: the line law (D1 from eq 9 at 5 m/s), the Gaussian-patch plume, a 32-beam laser, an
open arena sized to the swarm, the robots released in the default compact square. Each size runs
in its own process (clean memory figures) and reports the wall time per 10 Hz tick over the whole
run and over its second half (the swarm spread out into lines, the steady state), the real-time
factor, the split of a tick by phase (observe: the world's sensors; neighbours: the spatial index;
brain: brain_step; record: the trial recorder; step: kinematics, collisions, plume), the floor
(one numpy pass over the robots' arrays), and the memory per robot (RSS growth over an empty
world, divided by N). `--processes` also runs the same world through the processes engine
(one swarmd agent process per robot over Zenoh) for those sizes, in the same run, for the ratio.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time


def world_for(n: int, beams: int = 32, layout: str = "square") -> tuple[dict, tuple | None]:
    """(world, release region): "square" is the default release (a compact square of side
    0.4 sqrt(N) m: about six robots per square metre, everyone's Delta_d crowded); "front" a
    cross-wind strip 1 m deep at 0.5 m spacing (a deployed line: the density of a swarm at work)."""
    if layout == "front":
        length = 0.5 * n
        height = length + 10.0
        return ({"arena": {"width_m": 40.0, "height_m": height}, "wind": {"speed_mps": 5.0},
                 "plume": {"model": "gaussian", "source_xy": [1.0, height / 2]}, "laser": {"beams": beams}},
                (20.0, 21.0, 5.0, 5.0 + length))
    side = max(30.0, 4.0 * math.sqrt(n))
    return ({"arena": {"width_m": side, "height_m": side}, "wind": {"speed_mps": 5.0},
             "plume": {"model": "gaussian", "source_xy": [1.0, side / 2]}, "laser": {"beams": beams}}, None)


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def numpy_floor_ms(n: int, repeat: int = 200) -> float:
    """One elementwise numpy pass over N robots' (N, 2) arrays: the unit of work a tick is made of."""
    import numpy as np

    a = np.random.default_rng(0).random((n, 2))
    b = np.empty_like(a)
    t0 = time.perf_counter()
    for _ in range(repeat):
        np.multiply(a, 1.0001, out=b)
    return (time.perf_counter() - t0) / repeat * 1e3


def one_batch(n: int, seconds: float, beams: int, layout: str = "square") -> dict:
    from sim.batch import BatchEngine
    from sim.trial import TrialSetup

    base = rss_mb()
    world, region = world_for(n, beams, layout)
    engine = BatchEngine(n, world)
    setup = TrialSetup(seed=1, seconds=seconds, record_trajectory=False, release_region=region, min_separation_m=0.3)
    half = {}

    def progress(world):
        if world is not None and world.tick == int(round(seconds / 0.2)):
            half["t"] = time.perf_counter()
            half["timings"] = dict(engine.timings)

    t0 = time.perf_counter()
    out = engine.run_trial(setup, progress=progress)
    wall = time.perf_counter() - t0
    ticks = out["ticks"]
    tm = engine.timings
    second = {k: (tm[k] - half["timings"][k]) for k in ("observe", "neighbours", "brain", "record", "step")}
    second_ticks = tm["ticks"] - half["timings"]["ticks"]
    tick_ms = wall / ticks * 1e3
    steady_ms = (t0 + wall - half["t"]) / second_ticks * 1e3
    return {"engine": "batch", "layout": layout, "robots": n, "beams": beams, "ticks": ticks, "wall_s": round(wall, 2),
            "ms_per_tick": round(tick_ms, 3), "steady_ms_per_tick": round(steady_ms, 3),
            "realtime_factor": round(100.0 / tick_ms, 1), "steady_realtime_factor": round(100.0 / steady_ms, 1),
            "phases_ms_steady": {k: round(v / second_ticks * 1e3, 3) for k, v in second.items()},
            "floor_ms": round(numpy_floor_ms(n), 4),
            "mb_per_robot": round((rss_mb() - base) / n, 4), "established_s": out["time_to_formation_s"]}


def one_processes(n: int, seconds: float, beams: int, layout: str = "square") -> dict:
    from sim.processes import SimSwarm
    from sim.trial import TrialSetup

    t0 = time.monotonic()
    world, region = world_for(n, beams, layout)
    with SimSwarm(n, world, seed=1, agents_per_process="auto") as swarm:
        start_s = time.monotonic() - t0
        t1 = time.perf_counter()
        out = swarm.run_trial(TrialSetup(seed=1, seconds=seconds, record_trajectory=False, release_region=region,
                                         min_separation_m=0.3))
        wall = time.perf_counter() - t1
    tick_ms = wall / out["ticks"] * 1e3
    return {"engine": "processes", "layout": layout, "robots": n, "beams": beams, "ticks": out["ticks"],
            "start_s": round(start_s, 1),
            "wall_s": round(wall, 2), "ms_per_tick": round(tick_ms, 2), "realtime_factor": round(100.0 / tick_ms, 2)}


def run_child(kind: str, n: int, seconds: float, beams: int, layout: str) -> dict:
    r = subprocess.run([sys.executable, "-m", "bench.batch_speed", "--child", kind, str(n), str(seconds), str(beams), layout],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{kind} {n} robots failed: {r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", type=int, nargs="+", default=[10, 100, 1000, 10000])
    ap.add_argument("--seconds", type=float, default=60.0, help="sim seconds per size (default 60)")
    ap.add_argument("--beams", type=int, default=32)
    ap.add_argument("--processes", type=int, nargs="*", default=[10, 100],
                    help="sizes also run on the processes engine (default 10 100)")
    ap.add_argument("--layout", choices=["square", "front"], default="square",
                    help="square: the default compact release; front: a deployed cross-wind line")
    ap.add_argument("--child", nargs=5, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        kind, n, seconds, beams, layout = args.child
        fn = one_batch if kind == "batch" else one_processes
        print(json.dumps(fn(int(n), float(seconds), int(beams), layout)))
        return 0
    rows = []
    for n in args.robots:
        rows.append(run_child("batch", n, args.seconds, args.beams, args.layout))
        print(json.dumps(rows[-1]), flush=True)
        if n in (args.processes or []):
            rows.append(run_child("processes", n, min(args.seconds, 20.0), args.beams, args.layout))
            print(json.dumps(rows[-1]), flush=True)
    print(f"\n{'robots':>7} {'engine':>10} {'ms/tick':>9} {'steady':>8} {'x real time':>11} {'floor ms':>9} {'MB/robot':>9}")
    for r in rows:
        print(f"{r['robots']:>7} {r['engine']:>10} {r['ms_per_tick']:>9} {r.get('steady_ms_per_tick', ''):>8} "
              f"{r['realtime_factor']:>11} {r.get('floor_ms', ''):>9} {r.get('mb_per_robot', ''):>9}")
    by = {(r["robots"], r["engine"]): r for r in rows}
    for n in args.robots:
        if (n, "processes") in by:
            ratio = by[(n, "processes")]["ms_per_tick"] / by[(n, "batch")]["ms_per_tick"]
            print(f"{n} robots: batch is {ratio:.0f}x faster per tick than processes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
