"""The spacing-law sweep (paper section 2.4): the best cross-wind-line spacing for every
(wind speed, stability class, number of sensors), run on all cores with a progress bar.

One task is one (wind, class) pair: the offset kernel is built once and reused for every N.
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np
from swarmd.progress import progress_bar

from swarmd.errors import ConfigError
from swarmd.science.coverage import (DEFAULT_CELL_M, DEFAULT_K_M3PG, DEFAULT_Q_GPS, DEFAULT_REGION_M,
                                     DEFAULT_S_TH, CoverageModel)
from swarmd.science.dispersion import STABILITY_CLASSES, parse_stability
from swarmd.science.optimize import optimize_line

#: The paper's sweep: 0.1-15 m/s, N = 3-16, the four classes. 24 log-spaced winds.
FULL_WINDS_MPS = tuple(float(u) for u in np.round(np.geomspace(0.1, 15.0, 24), 4))
FULL_SENSORS = tuple(range(3, 17))
#: A quick sweep for demos and tests.
QUICK_WINDS_MPS = (0.1, 0.2, 0.5, 1.0, 2.0, 4.0, 8.0, 15.0)
QUICK_SENSORS = (4, 8, 12)


@dataclass(frozen=True)
class SweepSpec:
    """One sweep. The defaults are the full sweep of the paper (and of `swarm fit-law`)."""

    winds_mps: tuple[float, ...] = FULL_WINDS_MPS
    sensors: tuple[int, ...] = FULL_SENSORS
    stabilities: tuple[str, ...] = STABILITY_CLASSES
    k: float = DEFAULT_K_M3PG
    q_gps: float = DEFAULT_Q_GPS
    s_th: float = DEFAULT_S_TH
    cell_m: float = DEFAULT_CELL_M
    region_m: tuple[float, float] = DEFAULT_REGION_M

    def __post_init__(self):
        if not self.winds_mps:
            raise ConfigError("winds", list(self.winds_mps), "needs at least one wind speed")
        for u in self.winds_mps:
            if not (isinstance(u, (int, float)) and math.isfinite(u) and u > 0):
                raise ConfigError("winds", u, "every wind speed must be a finite number > 0 (m/s)")
        if not self.sensors:
            raise ConfigError("sensors", list(self.sensors), "needs at least one sensor count")
        for n in self.sensors:
            if isinstance(n, bool) or not isinstance(n, int) or n < 2:
                raise ConfigError("sensors", n, "every sensor count must be an integer >= 2 (a line needs two)")
        object.__setattr__(self, "stabilities", tuple(parse_stability(s) for s in self.stabilities))
        if not self.stabilities:
            raise ConfigError("stability", [], "needs at least one class")
        # Build one model to validate k, Q, S_th, cell and region before any worker starts.
        CoverageModel(self.winds_mps[0], self.stabilities[0], self.k, self.q_gps, self.s_th, self.cell_m, self.region_m)

    @property
    def n_tasks(self) -> int:
        return len(self.winds_mps) * len(self.stabilities)

    def describe(self) -> dict:
        return {"winds_mps": list(self.winds_mps), "sensors": list(self.sensors),
                "stabilities": list(self.stabilities), "k_m3pg": self.k, "q_gps": self.q_gps,
                "s_th": self.s_th, "cell_m": self.cell_m, "region_m": list(self.region_m)}


def _run_task(args) -> list[dict]:
    wind, stability, sensors, k, q, s_th, cell, region = args
    model = CoverageModel(wind, stability, k, q, s_th, cell, region)
    out = []
    for n in sensors:
        r = optimize_line(model, n)
        st = r.stats
        out.append({
            "wind_mps": wind, "stability": stability, "sensors": n,
            "spacing_m": r.line_spacing_m, "spacing_mean_m": st["spacing_mean_m"],
            "spacing_std_m": st["spacing_std_m"], "coverage_m2": r.coverage_m2,
            "plateau_m": r.extra.get("plateau_m"), "evaluations": r.evaluations,
        })
    return out


def run_sweep(spec: SweepSpec, workers: int | None = 2, progress: bool = True) -> tuple[list[dict], float]:
    """All line optima of the sweep, as records sorted by (class, wind, N), and the wall time (s).

    workers=2 by default (the target machine has two cores); None means one per CPU.
    """
    t0 = time.perf_counter()
    tasks = [(u, st, tuple(spec.sensors), spec.k, spec.q_gps, spec.s_th, spec.cell_m, tuple(spec.region_m))
             for st in spec.stabilities for u in spec.winds_mps]
    # Slow tasks (low wind: wide footprints) first, so both cores stay busy to the end.
    tasks.sort(key=lambda t: t[0])
    workers = min(int(workers or os.cpu_count() or 1), len(tasks))
    records: list[dict] = []
    bar = progress_bar(total=len(tasks), desc="sweep (wind x class)", unit="task", disable=not progress)
    if workers <= 1:
        for t in tasks:
            records.extend(_run_task(t))
            bar.update()
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for fut in as_completed([pool.submit(_run_task, t) for t in tasks]):
                records.extend(fut.result())
                bar.update()
    bar.close()
    order = {s: i for i, s in enumerate(STABILITY_CLASSES)}
    records.sort(key=lambda r: (order[r["stability"]], r["wind_mps"], r["sensors"]))
    return records, time.perf_counter() - t0
