"""Convergence statistics of the control law over many seeds, on the batch engine.

    python -m bench.convergence --robots 3 --depth 1.0 --seeds 50 --seconds 120
    python -m bench.convergence --robots 10 --depth 1.26 --seeds 30 --x-reach d2   # eq 13 as printed

Every seed is a trial of one batch (sim/batch.py): the robots released uniformly in a depth x width
rectangle (depth along the wind) with random headings, 5 m/s wind, the laser off and the walls far
away so that only the robot-to-robot law acts (as the control tests do). Prints how many seeds end
as one cross-wind line (spread and every gap within 10 % of D1), and the time the formation was
established (the formation's rule, docs/experiments.md): median and max.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--depth", type=float, default=1.0, help="release depth along the wind (m)")
    ap.add_argument("--width", type=float, default=None, help="release width across it (m); default: depth")
    ap.add_argument("--wind", type=float, default=5.0, help="wind speed (m/s), along +x")
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--formation", default="line")
    ap.add_argument("--x-reach", choices=("d2", "delta_d"), default="delta_d", help="where eq 13 ends")
    a = ap.parse_args(argv)

    from sim.batch import BatchEngine
    from sim.trial import TrialSetup
    from swarmd.control import is_line

    width = a.width if a.width is not None else a.depth
    world = {"arena": {"width_m": 40.0, "height_m": 40.0}, "plume": {"source_xy": [1.0, 20.0]},
             "wind": {"speed_mps": a.wind}, "laser": {"enabled": False}, "robot": {"radius_m": 0.05}}
    region = (20.0, 20.0 + a.depth, 20.0, 20.0 + width)
    engine = BatchEngine(a.robots, world, control={"x_reach": a.x_reach}, max_batch=max(1, a.seeds))
    setups = [TrialSetup(seed=s, seconds=a.seconds, formation=a.formation, release_region=region,
                         min_separation_m=0.3, record_trajectory=False) for s in range(a.seeds)]
    t0 = time.perf_counter()
    outs = engine.run_trials(setups)
    wall = time.perf_counter() - t0
    lines = [o for o in outs if is_line(np.array(o["final_poses"])[:, :2], np.array([1.0, 0.0]), o["d1_m"])]
    times = [o["time_to_formation_s"] for o in outs if o["time_to_formation_s"] is not None]
    d1 = outs[0]["d1_m"]
    print(f"{a.formation} (x_reach={a.x_reach}), {a.robots} robots, U={a.wind} m/s (D1={d1:.3f} m), "
          f"release {a.depth} x {width} m, {a.seconds:.0f} s: a line at the end in {len(lines)}/{a.seeds} seeds "
          f"({wall:.1f} s wall for all, one batch)")
    if times:
        print(f"  established in {len(times)}/{a.seeds}: median {statistics.median(times):.1f} s, max {max(times):.1f} s")
    missed = [s.seed for s, o in zip(setups, outs) if o not in lines]
    if missed:
        print(f"  no line: seeds {missed}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
