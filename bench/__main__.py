"""Run every bench module in turn: `python -m bench`. Add a module name to BENCH_MODULES to extend."""

from __future__ import annotations

import importlib
import sys
import time

BENCH_MODULES = [
    "bench.coverage_speed",
    "bench.sweep_time",
    "bench.world_speed",
    "bench.lockstep",
    "bench.campaign_time",
    "bench.load_30",
]


def main() -> int:
    failed = []
    for name in BENCH_MODULES:
        print(f"== {name}", flush=True)
        t0 = time.perf_counter()
        rc = importlib.import_module(name).main([])
        print(f"== {name}: exit {rc} in {time.perf_counter() - t0:.1f} s", flush=True)
        if rc:
            failed.append(name)
    if failed:
        print("failed: " + ", ".join(failed), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
