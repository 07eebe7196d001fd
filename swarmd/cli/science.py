"""`swarm optimize | coverage | fit-law | plot coverage`: the formation science of paper section 2.

Every argument is parsed with the shared value parsers of swarmd/cli/args.py, so that a bad value
ends with one line naming the argument and the value: ConfigError('--wind', '-1', 'must be > 0').
The JSON printed with --json is a stable contract (see docs/science.md).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from swarmd.cli.args import (direction, parse_count, parse_list, parse_pair, parse_positive, parse_region,
                             parse_stability_arg)
from swarmd.errors import ConfigError
from swarmd.law import EQ9, SpacingLaw
from swarmd.science.coverage import (DEFAULT_CELL_M, DEFAULT_K_M3PG, DEFAULT_Q_GPS, DEFAULT_REGION_M,
                                     DEFAULT_S_TH, CoverageModel)
from swarmd.science.dispersion import STABILITY_CLASSES

DEFAULT_STABILITY = "E-F"

# CoverageModel's field names -> the CLI argument that set them.
_MODEL_FIELD_TO_ARG = {"wind_mps": "--wind", "stability": "--stability", "k": "--k", "q_gps": "--q",
                       "s_th": "--sth", "cell_m": "--cell", "region_m": "--region",
                       "wind_dir_rad": "--wind-dir", "positions": "--positions"}


def _wind_list_item(part: str) -> list[float]:
    return [parse_positive("--winds", part)]


def _count_list_item(part: str) -> list[int]:
    if "-" in part[1:]:
        lo, hi = part.split("-", 1)
        a, b = parse_count("--sensors", lo, 2), parse_count("--sensors", hi, 2)
        if b < a:
            raise ConfigError("--sensors", part, "range must run low-high")
        return list(range(a, b + 1))
    return [parse_count("--sensors", part, 2)]


def _add_model_options(p, wind: bool = True) -> None:
    if wind:
        p.add_argument("--wind", required=True, metavar="U", help="mean wind speed U (m/s), > 0")
    p.add_argument("--stability", default=DEFAULT_STABILITY, metavar="CLASS",
                   help=f"Table 1 class: {', '.join(STABILITY_CLASSES)} (default {DEFAULT_STABILITY})")
    p.add_argument("--k", default=str(DEFAULT_K_M3PG), metavar="K",
                   help=f"sensor sensitivity k (m^3/g, Q in g/s; default {DEFAULT_K_M3PG:g}, see docs/science.md)")
    p.add_argument("--q", default=str(DEFAULT_Q_GPS), metavar="Q", help=f"release rate Q (g/s; default {DEFAULT_Q_GPS:g})")
    p.add_argument("--sth", default=str(DEFAULT_S_TH), metavar="S", help=f"threshold S_th (default {DEFAULT_S_TH:g})")
    p.add_argument("--cell", default=str(DEFAULT_CELL_M), metavar="H", help=f"cell side h (m; default {DEFAULT_CELL_M:g})")
    p.add_argument("--region", default=f"{DEFAULT_REGION_M[0]:g},{DEFAULT_REGION_M[1]:g}", metavar="W,H",
                   help="region [0,W]x[0,H] (m; default 50,50)")
    p.add_argument("--wind-dir", default="0", metavar="RAD",
                   help="direction the wind blows towards, radians CCW from +x (default 0; '90deg' also works)")


def _model_options(args, with_stability: bool = True) -> dict:
    wd = direction("--wind-dir", args.wind_dir)
    opts = {
        "k": parse_positive("--k", args.k),
        "q_gps": parse_positive("--q", args.q),
        "s_th": parse_positive("--sth", args.sth),
        "cell_m": parse_positive("--cell", args.cell),
        "region_m": parse_region(args.region),
        "wind_dir_rad": wd,
    }
    if with_stability:
        opts["stability"] = parse_stability_arg(args.stability)
    return opts


def _as_cli_error(exc: ConfigError, args) -> ConfigError:
    """Re-name a model field as the CLI argument that set it, with the value as typed."""
    name = _MODEL_FIELD_TO_ARG.get(exc.field, exc.field)
    raw = getattr(args, name.lstrip("-").replace("-", "_"), exc.value) if name.startswith("--") else exc.value
    return ConfigError(name, raw if isinstance(raw, str) else exc.value, exc.reason)


def build_model(args, wind_raw=None) -> CoverageModel:
    """The coverage model named by the CLI options; errors name the CLI argument."""
    wind = parse_positive("--wind", args.wind if wind_raw is None else wind_raw)
    opts = _model_options(args)
    if opts["s_th"] >= 1:
        raise ConfigError("--sth", args.sth, "must be < 1 (it is a probability threshold)")
    try:
        return CoverageModel(wind, **opts)
    except ConfigError as exc:
        raise _as_cli_error(exc, args) from None


def parse_positions(model: CoverageModel, raws) -> list[tuple[float, float]]:
    if not raws:
        raise ConfigError("--positions", raws, "needs at least one X,Y pair")
    w, h = model.region_m
    out = []
    for raw in raws:
        x, y = parse_pair("--positions", raw)
        if not (0 <= x <= w and 0 <= y <= h):
            raise ConfigError("--positions", raw, f"is outside the region [0, {w:g}] x [0, {h:g}] m")
        out.append((x, y))
    return out


def _print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2)
    sys.stdout.write("\n")


# --- swarm optimize ----------------------------------------------------------------------------
def _optimize(model: CoverageModel, n: int, free: bool, method: str, seed: int, starts: int):
    from swarmd.science.optimize import optimize_free, optimize_line

    if free:
        return optimize_free(model, n, method=method, seed=seed, starts=starts)
    return optimize_line(model, n)


def cmd_optimize(args) -> int:
    n = parse_count("--sensors", args.sensors, 1)
    model = build_model(args)
    seed = parse_count("--seed", args.seed, 0)
    starts = parse_count("--starts", args.starts, 1)
    free = args.mode == "free"
    if args.method != "global" and not free:
        raise ConfigError("--method", args.method, "only applies with --free")
    result = _optimize(model, n, free, args.method, seed, starts)
    out = result.to_json()
    out["model"] = model.describe()
    if args.json:
        _print_json(out)
    else:
        print(f"{n} sensors, U={model.wind_mps:g} m/s, class {model.stability}, {result.method}: "
              f"covered {out['coverage_m2']:.2f} m^2 ({out['evaluations']} evaluations, {out['seconds']:.2f} s)")
        print(f"spacing mean {out['spacing_mean_m']:.3f} m, std {out['spacing_std_m']:.3f} m, "
              f"downwind spread {out['downwind_spread_m']:.3f} m")
        print("positions (m): " + " ".join(f"{x:.2f},{y:.2f}" for x, y in out["positions"]))
    if args.plot:
        from swarmd.science.plots import plot_coverage

        plot_coverage(model, result.positions, args.plot)
    return 0


# --- swarm coverage ----------------------------------------------------------------------------
def coverage_report(model: CoverageModel, positions) -> dict:
    cells = model.coverage_cells(positions)
    return {"coverage_m2": round(cells * model.cell_area_m2, 6), "covered_cells": int(cells),
            "positions": [[float(x), float(y)] for x, y in positions],
            "evaluated_positions": [[round(float(x), 6), round(float(y), 6)] for x, y in model.snap(positions)],
            "model": model.describe()}


def cmd_coverage(args) -> int:
    model = build_model(args)
    positions = parse_positions(model, args.positions)
    out = coverage_report(model, positions)
    if args.json:
        _print_json(out)
    else:
        print(f"coverage_m2 {out['coverage_m2']:.2f}")
    if args.plot:
        from swarmd.science.plots import plot_coverage

        plot_coverage(model, positions, args.plot)
    return 0


# --- swarm plot coverage -----------------------------------------------------------------------
def cmd_plot_coverage(args) -> int:
    from swarmd.science.plots import plot_coverage

    model = build_model(args)
    if args.positions and args.sensors is not None:
        raise ConfigError("--positions", args.positions, "give either --positions or --sensors, not both")
    if args.positions:
        positions = parse_positions(model, args.positions)
    elif args.sensors is not None:
        n = parse_count("--sensors", args.sensors, 1)
        positions = _optimize(model, n, args.mode == "free", "global", parse_count("--seed", args.seed, 0), 6).positions
    else:
        raise ConfigError("--positions", None, "give --positions X,Y ... or --sensors N (optimised placement)")
    out = plot_coverage(model, positions, args.out, zoom=not args.full)
    print(f"wrote {out} (covered {model.coverage_m2(positions):.2f} m^2)")
    return 0


# --- swarm fit-law -----------------------------------------------------------------------------
def cmd_fit_law(args) -> int:
    from swarmd.science.fitlaw import dependence_summary, fit_law
    from swarmd.science.plots import plot_spacing_law
    from swarmd.science.sweep import FULL_SENSORS, FULL_WINDS_MPS, SweepSpec, run_sweep

    winds = parse_list("--winds", args.winds, _wind_list_item) if args.winds else list(FULL_WINDS_MPS)
    sensors = parse_list("--sensors", args.sensors, _count_list_item) if args.sensors else list(FULL_SENSORS)
    classes = parse_list("--stability", args.stability, lambda s: [parse_stability_arg(s)]) if args.stability \
        else list(STABILITY_CLASSES)
    workers = parse_count("--workers", args.workers, 1)
    if len(set(winds)) < 4:
        raise ConfigError("--winds", ",".join(f"{u:g}" for u in winds), "need at least 4 distinct winds to fit 4 coefficients")
    opts = _model_options(args, with_stability=False)
    if opts["s_th"] >= 1:
        raise ConfigError("--sth", args.sth, "must be < 1 (it is a probability threshold)")
    if opts["wind_dir_rad"] != 0.0:
        raise ConfigError("--wind-dir", args.wind_dir, "the sweep is done with the wind along +x")
    out_path = Path(args.out)
    if out_path.is_dir():
        raise ConfigError("--out", args.out, "is a directory, expected a file name like law.json")
    try:
        spec = SweepSpec(winds_mps=tuple(sorted(set(winds))), sensors=tuple(sorted(set(sensors))),
                         stabilities=tuple(dict.fromkeys(classes)), k=opts["k"], q_gps=opts["q_gps"],
                         s_th=opts["s_th"], cell_m=opts["cell_m"], region_m=opts["region_m"])
    except ConfigError as exc:
        raise _as_cli_error(exc, args) from None
    records, seconds = run_sweep(spec, workers=workers, progress=not args.quiet)
    meta = {"sweep": spec.describe(), "sweep_seconds": round(seconds, 2), "workers": workers,
            "dependence": dependence_summary(records)}
    law = fit_law(records, source=f"swarm fit-law ({len(records)} optima)", meta=meta)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    law.save(out_path)
    if args.records:
        Path(args.records).write_text(json.dumps(records, indent=1) + "\n")
    if args.plot:
        plot_spacing_law(records, law, EQ9, args.plot)
    summary = {"a": law.a, "b": law.b, "c": law.c, "d": law.d, "mse_m2": law.mse_m2,
               "mse_all_optima_m2": law.meta["mse_all_optima_m2"],
               "eq9_mse_vs_these_means_m2": law.meta["eq9_mse_vs_these_means_m2"],
               "optima": len(records), "seconds": round(seconds, 2), "out": str(out_path)}
    if args.json:
        _print_json(summary)
    else:
        print(f"f(U) = {law.a:.4g}*exp(-{law.b:.4g}*U) + {law.c:.4g}*U + {law.d:.4g}   "
              f"MSE {law.mse_m2:.3g} m^2 (eq 9 on the same points: {summary['eq9_mse_vs_these_means_m2']:.3g} m^2)")
        print(f"{len(records)} line optima in {seconds:.1f} s; law written to {out_path}")
    return 0


# --- registration ------------------------------------------------------------------------------
def register(subparsers) -> None:
    p = subparsers.add_parser("optimize", help="optimise the placement of N gas sensors (paper 2.3)",
                              description="Maximise the binary coverage (eq 7) of N sensors.")
    p.add_argument("--sensors", required=True, metavar="N", help="number of sensors, >= 1")
    _add_model_options(p)
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--line", dest="mode", action="store_const", const="line",
                      help="equally spaced cross-wind line, spacing searched (default)")
    mode.add_argument("--free", dest="mode", action="store_const", const="free",
                      help="free placement over the 2N coordinates")
    p.set_defaults(mode="line")
    p.add_argument("--method", default="global", choices=("global", "powell"),
                   help="free placement search: multi-start compass search (default) or Powell as in the paper")
    p.add_argument("--starts", default="6", metavar="S", help="random starts of the global search (default 6)")
    p.add_argument("--seed", default="0", metavar="SEED", help="random seed of the free search (default 0)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plot", metavar="PNG", help="also write a coverage map")
    p.set_defaults(func=cmd_optimize)

    p = subparsers.add_parser("coverage", help="covered area of given sensor positions (eq 7)")
    p.add_argument("--positions", nargs="+", required=True, metavar="X,Y", help="sensor positions in m")
    _add_model_options(p)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--plot", metavar="PNG", help="also write a coverage map")
    p.set_defaults(func=cmd_coverage)

    p = subparsers.add_parser("fit-law", help="sweep line optima and fit the spacing law f(U) (paper 2.4)",
                              description="Default: the full sweep (0.1-15 m/s x N=3..16 x four classes).")
    p.add_argument("--winds", nargs="+", metavar="U", help="wind speeds (m/s); default 24 log-spaced 0.1..15")
    p.add_argument("--sensors", nargs="+", metavar="N", help="sensor counts, e.g. 3-16 or 4,8 (default 3-16)")
    p.add_argument("--stability", nargs="+", metavar="CLASS", help="classes (default all four)")
    p.add_argument("--k", default=str(DEFAULT_K_M3PG), metavar="K", help="sensitivity k (m^3/g)")
    p.add_argument("--q", default=str(DEFAULT_Q_GPS), metavar="Q", help="release rate Q (g/s)")
    p.add_argument("--sth", default=str(DEFAULT_S_TH), metavar="S", help="threshold S_th")
    p.add_argument("--cell", default=str(DEFAULT_CELL_M), metavar="H", help="cell side h (m)")
    p.add_argument("--region", default="50,50", metavar="W,H", help="region (m)")
    p.set_defaults(wind_dir="0")
    p.add_argument("--workers", default="2", metavar="W", help="worker processes (default 2)")
    p.add_argument("--out", required=True, metavar="JSON", help="where to write the law (schema swarmd.spacing-law/1)")
    p.add_argument("--records", metavar="JSON", help="also write every line optimum of the sweep")
    p.add_argument("--plot", metavar="PNG", help="plot like Fig 8: optima, fitted f(U), eq 9")
    p.add_argument("--json", action="store_true", help="print the coefficients as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_fit_law)

    p = subparsers.add_parser("plot", help="figures of the formation science")
    plot_sub = p.add_subparsers(dest="plot_what", metavar="WHAT")
    plot_sub.required = True
    pc = plot_sub.add_parser("coverage", help="coverage map like Figs 4-6 (sensors, covered cells, wind arrow)")
    pc.add_argument("--positions", nargs="+", metavar="X,Y", help="sensor positions in m")
    pc.add_argument("--sensors", metavar="N", help="or: optimise N sensors and plot them")
    mode = pc.add_mutually_exclusive_group()
    mode.add_argument("--line", dest="mode", action="store_const", const="line")
    mode.add_argument("--free", dest="mode", action="store_const", const="free")
    pc.set_defaults(mode="line")
    pc.add_argument("--seed", default="0", metavar="SEED")
    _add_model_options(pc)
    pc.add_argument("--full", action="store_true", help="show the whole region instead of zooming on the coverage")
    pc.add_argument("--out", required=True, metavar="PNG")
    pc.set_defaults(func=cmd_plot_coverage)


# --- demo fallback -----------------------------------------------------------------------------
def run_demo(out_dir: Path) -> dict:
    """Small end-to-end run of the science for `swarm demo` (well under 60 s).

    D1 of the built-in law for a few winds, the best 5-sensor cross-wind line at 1 m/s (E-F),
    a small spacing sweep; writes coverage.png, law.png and science.json into out_dir.
    """
    from swarmd.science.fitlaw import FITTED_LAW_PATH
    from swarmd.science.optimize import optimize_line
    from swarmd.science.plots import plot_coverage, plot_spacing_law
    from swarmd.science.sweep import SweepSpec, run_sweep

    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    winds = (0.2, 0.5, 1.0, 2.0, 4.0)
    fitted = SpacingLaw.load(FITTED_LAW_PATH) if FITTED_LAW_PATH.exists() else None
    law_table = [{"wind_mps": u, "eq9_d1_m": round(EQ9.d1(u), 4),
                  "fitted_d1_m": round(fitted.d1(u), 4) if fitted else None} for u in winds]
    model = CoverageModel(1.0, "E-F")
    line = optimize_line(model, 5)
    plot_coverage(model, line.positions, out_dir / "coverage.png",
                  title=f"5 sensors, 1 m/s, E-F: best cross-wind line, {line.coverage_m2:.1f} m$^2$")
    records, _ = run_sweep(SweepSpec(winds_mps=(0.1, 0.2, 0.5, 1.0, 2.0, 4.0, 8.0, 15.0), sensors=(5,),
                                     stabilities=("A-B", "E-F")), workers=1, progress=False)
    plot_spacing_law(records, fitted or EQ9, EQ9, out_dir / "law.png",
                     title="Optimal spacing of 5 sensors (A-B, E-F), shipped fitted law and eq 9")
    result = {"law": law_table, "line_5_sensors_1mps": line.to_json(), "model": model.describe(),
              "sweep_5_sensors": [{k: r[k] for k in ("wind_mps", "stability", "spacing_m", "coverage_m2")}
                                  for r in records],
              "files": ["coverage.png", "law.png", "science.json"], "seconds": None}
    result["seconds"] = round(time.perf_counter() - t0, 2)
    (out_dir / "science.json").write_text(json.dumps(result, indent=2) + "\n")
    print("science demo: spacing law D1(U): " + ", ".join(f"{r['wind_mps']:g} m/s -> {r['eq9_d1_m']:.2f} m"
                                                       for r in law_table))
    print(f"science demo: best 5-sensor line at 1 m/s (E-F): spacing {line.line_spacing_m:.2f} m, "
          f"covered {line.coverage_m2:.1f} m^2; wrote {out_dir}/coverage.png, law.png, science.json "
          f"({result['seconds']:.1f} s)")
    return result
