"""Fit the spacing law f(U) = a*exp(-b*U) + c*U + d (paper eqs 8-9) to sweep optima."""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy.optimize import curve_fit

from swarmd.errors import ConfigError
from swarmd.law import EQ9, SpacingLaw

#: The law fitted by the full sweep, shipped as package data (see docs/science.md).
FITTED_LAW_PATH = Path(__file__).resolve().parent.parent / "data" / "law-fitted.json"


def law_form(u, a, b, c, d):
    """The paper's regression form, eqs 8 and 9."""
    return a * np.exp(-b * u) + c * u + d


def mean_spacing_by_wind(records) -> tuple[np.ndarray, np.ndarray]:
    """(winds, mean optimal spacing over N and classes) - the points the paper fits (Fig 8)."""
    groups: dict[float, list[float]] = defaultdict(list)
    for r in records:
        groups[float(r["wind_mps"])].append(float(r["spacing_m"]))
    us = np.array(sorted(groups))
    return us, np.array([np.mean(groups[u]) for u in us])


def fit_law(records, source: str = "fitted", meta: dict | None = None) -> SpacingLaw:
    """Least-squares fit (scipy curve_fit) of f(U) to the per-wind mean spacings.

    mse_m2 is the mean squared error over those means (as the paper reports for eq 9);
    meta also holds the MSE over every individual optimum.
    """
    us, ds = mean_spacing_by_wind(records)
    if len(us) < 4:
        raise ConfigError("winds", list(us), "need at least 4 distinct wind speeds to fit 4 coefficients")
    p0 = (EQ9.a, EQ9.b, EQ9.c, EQ9.d)
    try:
        popt, _ = curve_fit(law_form, us, ds, p0=p0, bounds=([0, 0, -np.inf, -np.inf], [np.inf, 100, np.inf, np.inf]),
                            maxfev=20000)
    except RuntimeError as exc:
        raise ConfigError("records", len(records), f"the fit did not converge ({exc})") from None
    a, b, c, d = (float(v) for v in popt)
    mse_means = float(np.mean((law_form(us, *popt) - ds) ** 2))
    all_u = np.array([float(r["wind_mps"]) for r in records])
    all_d = np.array([float(r["spacing_m"]) for r in records])
    mse_all = float(np.mean((law_form(all_u, *popt) - all_d) ** 2))
    eq9_mse = float(np.mean((law_form(us, EQ9.a, EQ9.b, EQ9.c, EQ9.d) - ds) ** 2))
    info = dict(meta or {})
    info.update({"mse_all_optima_m2": mse_all, "eq9_mse_vs_these_means_m2": eq9_mse,
                 "n_optima": len(records), "winds_mps": [float(u) for u in us],
                 "mean_spacing_m": [float(v) for v in ds]})
    law = SpacingLaw(a=a, b=b, c=c, d=d, source=source, wind_min_mps=float(us.min()),
                     wind_max_mps=float(us.max()), mse_m2=mse_means, meta=info)
    lo, _ = law.range_m()
    if not math.isfinite(lo) or lo <= 0:
        # A law that gives D1 <= 0 cannot be loaded by a robot; say so rather than ship it.
        raise ConfigError("fit", [a, b, c, d], f"the fitted law gives D1 <= 0 ({lo:.3f} m) in its wind range")
    return law


def dependence_summary(records) -> list[dict]:
    """Per wind: how much the optimal spacing moves with N and with the class (Conclusion 2).

    spread_over_n_m      largest (max - min over N) among the classes
    spread_over_class_m  largest (max - min over the classes) among the sensor counts
    """
    by_wind: dict[float, list[dict]] = defaultdict(list)
    for r in records:
        by_wind[float(r["wind_mps"])].append(r)
    out = []
    for u in sorted(by_wind):
        rs = by_wind[u]
        per_class: dict[str, list[float]] = defaultdict(list)
        per_n: dict[int, list[float]] = defaultdict(list)
        for r in rs:
            per_class[r["stability"]].append(float(r["spacing_m"]))
            per_n[int(r["sensors"])].append(float(r["spacing_m"]))
        spacings = [float(r["spacing_m"]) for r in rs]
        out.append({
            "wind_mps": u,
            "mean_spacing_m": float(np.mean(spacings)),
            "spread_over_n_m": float(max(max(v) - min(v) for v in per_class.values())),
            "spread_over_class_m": float(max(max(v) - min(v) for v in per_n.values())),
            "class_means_m": {k: float(np.mean(v)) for k, v in per_class.items()},
        })
    return out
