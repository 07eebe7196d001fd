"""Fast coverage evaluator against a direct evaluation of eqs 2, 3 and 6 over the whole grid.

Both evaluate the same random placements of N sensors; the covered-cell counts must be equal.
Prints the per-placement times and their ratio (target >= 50x at N=10, 50 x 50 m, 0.1 m cells).

    python -m bench.coverage_speed [--sensors 10] [--placements 20] [--wind 1] [--stability E-F]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from swarmd.progress import progress_bar

from swarmd.science.coverage import CoverageModel
from swarmd.science.formation import crosswind_line


def placements(model: CoverageModel, n: int, count: int, seed: int) -> list[np.ndarray]:
    """Half random clouds in the downwind third, half cross-wind lines: both kinds the optimizer visits."""
    rng = np.random.default_rng(seed)
    w, h = model.region_m
    out = []
    for i in range(count):
        if i % 2:
            out.append(crosswind_line(n, rng.uniform(0.2, 2.0), model.region_m))
        else:
            out.append(rng.uniform([2 * w / 3, h / 3], [w, 2 * h / 3], (n, 2)))
    return out


def run(n: int = 10, count: int = 20, wind: float = 1.0, stability: str = "E-F", cell: float = 0.1,
        region=(50.0, 50.0), seed: int = 0) -> dict:
    model = CoverageModel(wind, stability, cell_m=cell, region_m=region)
    t0 = time.perf_counter()
    _ = model.log_miss_kernel  # built once per model, shared by every evaluation
    kernel_s = time.perf_counter() - t0
    model.sensor_box(n)
    cases = placements(model, n, count, seed)
    fast, direct = [], []
    t_fast = t_direct = 0.0
    for pos in progress_bar(cases, desc="placements", unit="placement"):
        t = time.perf_counter()
        fast.append(model.coverage_cells(pos))
        t_fast += time.perf_counter() - t
        t = time.perf_counter()
        direct.append(model.direct_coverage_cells(pos))
        t_direct += time.perf_counter() - t
    equal = fast == direct
    return {"sensors": n, "placements": count, "wind_mps": wind, "stability": stability, "cell_m": cell,
            "region_m": list(region), "grid_cells": model.grid.nx * model.grid.ny, "equal": equal,
            "kernel_build_s": kernel_s, "fast_ms_per_placement": 1e3 * t_fast / count,
            "direct_ms_per_placement": 1e3 * t_direct / count, "speedup": t_direct / t_fast,
            "speedup_incl_kernel": t_direct / (t_fast + kernel_s)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="fast vs direct coverage evaluation")
    ap.add_argument("--sensors", type=int, default=10)
    ap.add_argument("--placements", type=int, default=20)
    ap.add_argument("--wind", type=float, default=1.0)
    ap.add_argument("--stability", default="E-F")
    ap.add_argument("--cell", type=float, default=0.1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    r = run(args.sensors, args.placements, args.wind, args.stability, args.cell)
    if args.json:
        print(json.dumps(r, indent=2))
    else:
        print(f"N={r['sensors']}, {r['region_m'][0]:g}x{r['region_m'][1]:g} m, cell {r['cell_m']:g} m "
              f"({r['grid_cells']} cells), U={r['wind_mps']:g} m/s, {r['stability']}, {r['placements']} placements")
        print(f"results equal: {r['equal']}")
        print(f"fast   {r['fast_ms_per_placement']:.3f} ms/placement (+ kernel built once: {1e3 * r['kernel_build_s']:.0f} ms)")
        print(f"direct {r['direct_ms_per_placement']:.1f} ms/placement")
        print(f"speed ratio {r['speedup']:.0f}x ({r['speedup_incl_kernel']:.0f}x counting the kernel build)")
    return 0 if r["equal"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
