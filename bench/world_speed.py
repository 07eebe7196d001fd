"""Time one lockstep tick of the simulated world: step() plus observe() for every robot.

Robots are released in a cluster 10-20 m downwind and driven with random commands, so they meet
walls, each other and the plume. Prints ms per tick (median and 95th percentile) for each swarm
size and plume model; the target is well under 10 ms at 10 robots with default settings.

    python -m bench.world_speed [--robots 10 30] [--ticks 300] [--models gaussian filament] [--map]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from swarmd.progress import progress_bar

from swarmd.driver import Command
from sim.world import World


def time_ticks(n_robots: int, model: str, ticks: int, use_map: bool = False, seed: int = 0) -> np.ndarray:
    """Per-tick wall times (s) of step() + observe() for all robots."""
    if use_map:
        cfg = {"arena": {"width_m": 8.0, "height_m": 6.0, "map": "lab.yaml"},
               "plume": {"model": model, "source_xy": [1.0, 3.0]}}
        region = (0.5, 3.8, 0.5, 5.5)
    else:
        cfg = {"plume": {"model": model}}
        region = (10.0, 20.0, 14.0, 26.0)
    w = World(cfg, seed=seed)
    ids = [f"r{i:02d}" for i in range(n_robots)]
    w.random_release(ids, region=region, min_separation_m=0.3)
    rng = np.random.default_rng(seed)
    for _ in range(100):  # warm up: let a filament plume fill in
        w.step({})
    times = np.empty(ticks)
    for k in progress_bar(range(ticks), desc=f"{n_robots} robots, {model}{' +map' if use_map else ''}", leave=False):
        cmds = {r: Command(float(rng.uniform(0, 0.1)), float(rng.uniform(-1, 1))) for r in ids}
        t0 = time.perf_counter()
        w.step(cmds)
        for r in ids:
            w.observe(r)
        times[k] = time.perf_counter() - t0
    return times


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[10, 30])
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--models", nargs="+", default=["gaussian", "filament"])
    ap.add_argument("--map", action="store_true", help="also run in the example ROS map (sim/maps/lab.yaml)")
    args = ap.parse_args(argv)
    print(f"{'robots':>6} {'plume':>9} {'arena':>8} {'median ms/tick':>15} {'p95 ms/tick':>12}")
    for use_map in ([False, True] if args.map else [False]):
        for model in args.models:
            for n in args.robots:
                t = time_ticks(n, model, args.ticks, use_map) * 1e3
                arena = "lab map" if use_map else "30x40 m"
                print(f"{n:>6} {model:>9} {arena:>8} {np.median(t):>15.2f} {np.percentile(t, 95):>12.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
