"""Wall time of the full spacing-law sweep (14 N x 24 winds x 4 classes, line optimum, 0.1 m cells,
50 x 50 m) on 2 worker processes, and the law it fits. Target: under 10 minutes.

    python -m bench.sweep_time [--workers 2] [--out /tmp/law.json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile

from swarmd.science.fitlaw import fit_law
from swarmd.science.sweep import SweepSpec, run_sweep


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="time the full spacing-law sweep")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=os.path.join(tempfile.gettempdir(), "swarmd-bench-law.json"))
    args = ap.parse_args(argv)
    spec = SweepSpec()
    records, seconds = run_sweep(spec, workers=args.workers)
    law = fit_law(records, source="bench.sweep_time")
    law.save(args.out)
    evaluations = sum(r["evaluations"] for r in records)
    print(json.dumps({
        "optima": len(records), "winds": len(spec.winds_mps), "sensors": len(spec.sensors),
        "classes": len(spec.stabilities), "cell_m": spec.cell_m, "workers": args.workers,
        "seconds": round(seconds, 1), "coverage_evaluations": evaluations,
        "law": {"a": law.a, "b": law.b, "c": law.c, "d": law.d, "mse_m2": law.mse_m2}, "out": args.out,
    }, indent=2))
    return 0 if seconds < 600 else 1


if __name__ == "__main__":
    raise SystemExit(main())
