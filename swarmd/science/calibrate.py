"""Which sensitivity k (m^3/g, Q in g/s) reproduces the paper's spacing law (eq 9)?

Eq 2 depends on k and Q only through k*Q, and for x small against the Table 1 curvature terms
(x << 1/0.0004 m) the single-sensor footprint {P > S_th} is self-similar: its length and width
both scale as sqrt(k*Q / U). So the optimal spacing scales as sqrt(k), and k can be chosen by
matching the sweep's per-wind mean spacing to eq 9. This module runs a reduced sweep for a few
values of k and reports the mean squared difference to eq 9.

    python -m swarmd.science.calibrate            # prints a markdown table
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from swarmd.law import EQ9
from swarmd.science.fitlaw import mean_spacing_by_wind
from swarmd.science.sweep import SweepSpec, run_sweep

CALIBRATION_WINDS_MPS = (0.1, 0.2, 0.5, 1.0, 2.0, 4.0, 8.0, 15.0)
CALIBRATION_SENSORS = (3, 8, 16)
CALIBRATION_K = (25.0, 35.0, 40.0, 45.0, 50.0, 55.0, 60.0, 100.0, 1e5)


def calibrate(k_values=CALIBRATION_K, winds=CALIBRATION_WINDS_MPS, sensors=CALIBRATION_SENSORS,
              workers: int = 2, progress: bool = True) -> list[dict]:
    """For each k: per-wind mean optimal line spacing (over N and classes) and its MSE to eq 9."""
    rows = []
    for k in k_values:
        records, seconds = run_sweep(SweepSpec(winds_mps=tuple(winds), sensors=tuple(sensors), k=float(k)),
                                     workers=workers, progress=progress)
        us, ds = mean_spacing_by_wind(records)
        eq9 = np.array([EQ9.d1(u) for u in us])
        rows.append({"k_m3pg": float(k), "winds_mps": us.tolist(), "mean_spacing_m": ds.tolist(),
                     "eq9_m": eq9.tolist(), "mse_vs_eq9_m2": float(np.mean((ds - eq9) ** 2)),
                     "seconds": seconds})
    return rows


def markdown_table(rows: list[dict]) -> str:
    winds = rows[0]["winds_mps"]
    head = "| k (m^3/g) | " + " | ".join(f"U={u:g}" for u in winds) + " | MSE vs eq 9 (m^2) |"
    sep = "|" + "---|" * (len(winds) + 2)
    lines = [head, sep, "| eq 9 | " + " | ".join(f"{v:.3f}" for v in rows[0]["eq9_m"]) + " | - |"]
    for r in rows:
        lines.append(f"| {r['k_m3pg']:g} | " + " | ".join(f"{v:.3f}" for v in r["mean_spacing_m"])
                     + f" | {r['mse_vs_eq9_m2']:.4f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=float, nargs="+", default=list(CALIBRATION_K))
    ap.add_argument("--json", help="also write the rows to this JSON file")
    args = ap.parse_args(argv)
    rows = calibrate(args.k)
    print(markdown_table(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
