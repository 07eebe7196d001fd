"""PNG figures (matplotlib, Agg): coverage maps like the paper's Figs 4-6, the spacing law like
Fig 8, and coverage against wind like Fig 9."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from swarmd.science.coverage import CoverageModel  # noqa: E402


def plot_coverage(model: CoverageModel, positions, out_path, title: str | None = None, zoom: bool = True) -> Path:
    """Coverage map: covered cells white on the combined probability (eq 3), sensors as red
    circles, an arrow along the wind. With zoom, the view is cropped to the covered area."""
    pos = model.snap(positions)
    prob = model.probability_map(pos)
    covered = prob > model.s_th
    w, h = model.region_m
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    ax.imshow(np.clip(prob, 0, 1).T, origin="lower", extent=(0, w, 0, h), cmap="viridis", vmin=0, vmax=1,
              interpolation="nearest")
    ax.contourf(*model.grid.centres_m(), covered.T.astype(float), levels=[0.5, 1.5], colors=["white"], alpha=0.85)
    ax.scatter(pos[:, 0], pos[:, 1], s=36, facecolors="none", edgecolors="red", linewidths=1.5, label="sensors")
    xmin, xmax, ymin, ymax = 0.0, w, 0.0, h
    if zoom:
        ii, jj = np.nonzero(covered)
        xs = np.concatenate([pos[:, 0], (ii + 0.5) * model.cell_m])
        ys = np.concatenate([pos[:, 1], (jj + 0.5) * model.cell_m])
        pad = max(1.0, 0.1 * max(np.ptp(xs), np.ptp(ys)))
        xmin, xmax = max(0.0, xs.min() - pad), min(w, xs.max() + pad)
        ymin, ymax = max(0.0, ys.min() - pad), min(h, ys.max() + pad)
        ax.set_xlim(xmin, xmax)
        ax.set_ylim(ymin, ymax)
    ux, uy = model.wind_unit
    span = min(xmax - xmin, ymax - ymin)
    ax.annotate("", xy=(xmin + 0.08 * span + 0.15 * span * ux, ymax - 0.1 * span + 0.15 * span * uy),
                xytext=(xmin + 0.08 * span, ymax - 0.1 * span),
                arrowprops=dict(arrowstyle="->", color="orange", lw=2))
    ax.text(xmin + 0.08 * span, ymax - 0.05 * span, f"wind {model.wind_mps:g} m/s", color="orange", fontsize=9)
    area = np.count_nonzero(covered) * model.cell_area_m2
    ax.set_title(title or f"{len(pos)} sensors, class {model.stability}: covered {area:.1f} m$^2$")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def plot_spacing_law(records, fitted_law, reference_law, out_path, title: str | None = None) -> Path:
    """Fig 8 style: optimal neighbour spacing against wind speed (one marker set per class),
    the fitted f(U) and the paper's eq 9."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    classes = sorted({r["stability"] for r in records})
    markers = dict(zip(classes, "osD^v"))
    for st in classes:
        us = [r["wind_mps"] for r in records if r["stability"] == st]
        ds = [r["spacing_m"] for r in records if r["stability"] == st]
        ax.scatter(us, ds, s=14, marker=markers[st], alpha=0.5, label=f"optima, {st}")
    u_all = [r["wind_mps"] for r in records]
    grid = np.linspace(min(u_all), max(u_all), 400)
    ax.plot(grid, [fitted_law.d1(u) for u in grid], "r-", lw=2, label="fitted f(U)")
    ax.plot(grid, [reference_law.d1(u) for u in grid], "k--", lw=1.5, label="paper eq 9")
    ax.set_xscale("log")
    ax.set_xlabel("wind speed U (m/s)")
    ax.set_ylabel("optimal neighbour spacing D1 (m)")
    ax.set_title(title or "Optimal cross-wind spacing against wind speed")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def plot_coverage_vs_wind(records, n_sensors: int, out_path) -> Path:
    """Fig 9 style: best line coverage of N sensors against wind speed, one curve per class."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for st in sorted({r["stability"] for r in records}):
        rs = sorted((r for r in records if r["stability"] == st and r["sensors"] == n_sensors),
                    key=lambda r: r["wind_mps"])
        if rs:
            ax.plot([r["wind_mps"] for r in rs], [r["coverage_m2"] for r in rs], "o-", ms=3, label=st)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("wind speed U (m/s)")
    ax.set_ylabel(f"covered area of {n_sensors} sensors (m$^2$)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out
