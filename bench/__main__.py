"""Run every bench module in turn: `python -m bench`. Add a module to BENCH_MODULES to extend."""

from __future__ import annotations

import sys
import time

from bench import batch_speed, campaign_time, coverage_speed, flood, load_30, lockstep, sweep_time, world_speed

BENCH_MODULES = [coverage_speed, sweep_time, world_speed, batch_speed, lockstep, flood, campaign_time, load_30]


def main() -> int:
    failed = []
    for module in BENCH_MODULES:
        name = module.__name__
        print(f"== {name}", flush=True)
        t0 = time.perf_counter()
        rc = module.main([])
        print(f"== {name}: exit {rc} in {time.perf_counter() - t0:.1f} s", flush=True)
        if rc:
            failed.append(name)
    if failed:
        print("failed: " + ", ".join(failed), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
