"""Check the paper's Conclusions 1 and 2 with our model and write the figures of docs/science.md.

Conclusion 1 (a cross-wind line with equal spacing is optimal): for a set of (U, N, class) the
best line is compared with the free-placement optimum (multi-start compass search, seeded with
the line, so it can only tie or win) and with Powell from a random start as in the paper.
Conclusion 2 (the spacing depends on U, hardly on N or class) is read off the sweep records.

    python -m swarmd.science.conclusions --records docs/science/sweep-records.json --out docs/science
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from swarmd.progress import progress_bar

from swarmd.science.coverage import CoverageModel
from swarmd.science.fitlaw import dependence_summary
from swarmd.science.optimize import optimize_free, optimize_line
from swarmd.science.plots import plot_coverage, plot_coverage_vs_wind

CASES = [(u, n, st) for st in ("A-B", "E-F") for u in (0.2, 1.0, 4.0) for n in (4, 8)]


def conclusion1(cases=CASES, starts: int = 6, seed: int = 0) -> list[dict]:
    rows = []
    for u, n, st in progress_bar(cases, desc="line vs free", unit="case"):
        model = CoverageModel(u, st)
        line = optimize_line(model, n)
        free = optimize_free(model, n, method="global", starts=starts, seed=seed)
        powell = optimize_free(model, n, method="powell", seed=seed)
        fs = free.stats
        rows.append({"wind_mps": u, "sensors": n, "stability": st,
                     "line_m2": line.coverage_m2, "line_spacing_m": line.line_spacing_m,
                     "free_m2": free.coverage_m2, "powell_m2": powell.coverage_m2,
                     "free_gain_pct": 100.0 * (free.coverage_m2 / line.coverage_m2 - 1.0),
                     "free_downwind_spread_m": fs["downwind_spread_m"], "free_spacing_mean_m": fs["spacing_mean_m"],
                     "free_spacing_std_m": fs["spacing_std_m"], "free_best_start": free.extra["best_start"],
                     "free_positions": free.positions.tolist(), "free_seconds": free.seconds})
    return rows


def conclusion1_table(rows) -> str:
    lines = ["| U (m/s) | N | class | best line (m^2) | line D (m) | free optimum (m^2) | gain | downwind spread (m) "
             "| free spacing mean/std (m) | Powell (m^2) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['wind_mps']:g} | {r['sensors']} | {r['stability']} | {r['line_m2']:.2f} | "
                     f"{r['line_spacing_m']:.2f} | {r['free_m2']:.2f} | {r['free_gain_pct']:+.1f}% | "
                     f"{r['free_downwind_spread_m']:.2f} | {r['free_spacing_mean_m']:.2f} / {r['free_spacing_std_m']:.2f} | "
                     f"{r['powell_m2']:.2f} |")
    return "\n".join(lines)


def conclusion2_table(records) -> str:
    lines = ["| U (m/s) | mean D (m) | A-B | C | D | E-F | spread over N (m) | spread over class (m) |",
             "|---|---|---|---|---|---|---|---|"]
    for row in dependence_summary(records):
        cm = row["class_means_m"]
        lines.append(f"| {row['wind_mps']:g} | {row['mean_spacing_m']:.3f} | "
                     + " | ".join(f"{cm.get(s, float('nan')):.3f}" for s in ("A-B", "C", "D", "E-F"))
                     + f" | {row['spread_over_n_m']:.3f} | {row['spread_over_class_m']:.3f} |")
    return "\n".join(lines)


def figures(out_dir: Path, records, rows) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    plot_coverage_vs_wind(records, 10, out_dir / "fig9-coverage-10-sensors.png")
    model = CoverageModel(0.2, "E-F")
    line = optimize_line(model, 4)
    plot_coverage(model, line.positions, out_dir / "fig5-line-4-sensors-0.2mps.png",
                  title=f"4 sensors, 0.2 m/s, E-F: best line, {line.coverage_m2:.1f} m$^2$")
    free = optimize_free(model, 4, starts=6)
    plot_coverage(model, free.positions, out_dir / "fig5-free-4-sensors-0.2mps.png",
                  title=f"4 sensors, 0.2 m/s, E-F: free optimum, {free.coverage_m2:.1f} m$^2$")
    for u in (0.2, 0.5, 2.0, 4.0):
        m = CoverageModel(u, "E-F")
        r = optimize_line(m, 7)
        plot_coverage(m, r.positions, out_dir / f"fig6-line-7-sensors-{u:g}mps.png",
                      title=f"7 sensors, {u:g} m/s, E-F: D={r.line_spacing_m:.2f} m, {r.coverage_m2:.1f} m$^2$")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--records", required=True, help="sweep records written by swarm fit-law --records")
    ap.add_argument("--out", default="docs/science", help="directory for the figures and conclusions.json")
    args = ap.parse_args(argv)
    from swarmd.files import MIB, read_text

    records = json.loads(read_text(args.records, "--records", 256 * MIB))
    rows = conclusion1()
    out = Path(args.out)
    figures(out, records, rows)
    (out / "conclusions.json").write_text(json.dumps(rows, indent=1) + "\n")
    print("## Conclusion 1\n\n" + conclusion1_table(rows) + "\n\n## Conclusion 2\n\n" + conclusion2_table(records))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
