"""Placement optimizer (paper section 2.3): maximise cover(S) (eq 7) over sensor positions.

Three searches:

* `optimize_line`  - a cross-wind line with equal spacing; only the spacing is searched (1-D).
* `optimize_free(method="powell")` - the paper's method: Powell over the 2N coordinates, with
  bounds (scipy.optimize.minimize, method="Powell").
* `optimize_free(method="global")` - multi-start compass (pattern) search on the cell lattice.

Why a pattern search: sensors stand for their cells (see coverage.py), so cover(S) is piecewise
constant, flat inside every cell and with jumps between cells. Powell's line minimisations fit
parabolas through samples of that staircase and stall on its plateaus. A compass search moves
one sensor at a time by whole cells (s = 2^j cells, halving down to one cell), so every trial is
a different placement, and a move is kept only when it strictly increases the covered area. One
move changes one sensor, so a trial costs one kernel subtraction and one addition over the
bounding box that can hold covered cells. Several starts (random clouds near the downwind edge,
sized from the one-sensor footprint, plus optionally the line optimum) deal with local optima.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from swarmd.errors import ConfigError
from swarmd.science.coverage import CoverageModel
from swarmd.science.formation import crosswind_line, formation_stats, max_line_spacing_m


@dataclass
class PlacementResult:
    """An optimised placement. positions are the cell centres the model evaluated (m)."""

    positions: np.ndarray
    coverage_m2: float
    evaluations: int
    seconds: float
    method: str
    wind_dir_rad: float = 0.0
    line_spacing_m: float | None = None
    extra: dict = field(default_factory=dict)

    @property
    def stats(self) -> dict:
        return formation_stats(self.positions, self.wind_dir_rad)

    def to_json(self) -> dict:
        """The stable JSON contract of `swarm optimize --json`."""
        out = {
            "positions": [[round(float(x), 6), round(float(y), 6)] for x, y in self.positions],
            "coverage_m2": round(self.coverage_m2, 6),
            **{k: round(v, 6) for k, v in self.stats.items()},
            "evaluations": int(self.evaluations),
            "seconds": round(self.seconds, 4),
            "method": self.method,
        }
        if self.line_spacing_m is not None:
            out["line_spacing_m"] = round(self.line_spacing_m, 6)
        return out


def _check_n(n_sensors) -> int:
    if isinstance(n_sensors, bool):
        raise ConfigError("sensors", n_sensors, "must be an integer >= 1")
    try:
        n = int(n_sensors)
    except (TypeError, ValueError):
        raise ConfigError("sensors", n_sensors, "must be an integer >= 1") from None
    if n != n_sensors or n < 1:
        raise ConfigError("sensors", n_sensors, "must be an integer >= 1")
    return n


# --- 1-D: the cross-wind line -----------------------------------------------------------------
def line_coverage_m2(model: CoverageModel, n_sensors: int, spacing_m: float) -> float:
    """Covered area (m^2) of an equally spaced cross-wind line at the downwind edge."""
    return model.coverage_m2(crosswind_line(n_sensors, spacing_m, model.region_m, model.wind_dir_rad))


def optimize_line(model: CoverageModel, n_sensors: int, max_spacing_m: float | None = None) -> PlacementResult:
    """Best spacing of an equally spaced cross-wind line of N sensors at the downwind edge.

    A coarse scan of the spacing (about 120 values from 0 to the widest line that fits, or to
    max_spacing_m) is refined around its three best values with a step small enough that the
    outermost sensor moves by at most half a cell. Among the spacings that reach the best
    coverage in the refined scan, the middle of the run is returned.
    """
    n = _check_n(n_sensors)
    t0 = time.perf_counter()
    ev0 = model.evaluations
    region, wd, h = model.region_m, model.wind_dir_rad, model.cell_m
    if n == 1:
        pos = model.snap(crosswind_line(1, 0.0, region, wd))
        return PlacementResult(pos, model.coverage_m2(pos), model.evaluations - ev0,
                               time.perf_counter() - t0, "line", wd, 0.0)
    d_max = max_line_spacing_m(n, region, wd)
    if max_spacing_m is not None:
        d_max = min(d_max, float(max_spacing_m))
    fine = h / (n - 1)  # outermost sensor moves h/2 per step
    coarse = max(2 * fine, d_max / 120.0)
    cache: dict[float, int] = {}

    def cells(d: float) -> int:
        key = round(d, 9)
        if key not in cache:
            cache[key] = model.coverage_cells(crosswind_line(n, d, region, wd))
        return cache[key]

    grid = np.arange(0.0, d_max + 1e-12, coarse)
    values = np.array([cells(d) for d in grid])
    for i in np.argsort(-values, kind="stable")[:3]:
        lo, hi = max(grid[i] - coarse, 0.0), min(grid[i] + coarse, d_max)
        for d in np.arange(lo, hi + 1e-12, fine):
            cells(float(d))
    ds = np.array(sorted(cache))
    vs = np.array([cache[d] for d in ds])
    best = vs.max()
    first = int(np.argmax(vs == best))
    last = first
    while last + 1 < len(vs) and vs[last + 1] == best:
        last += 1
    d_best = float(ds[(first + last) // 2])
    pos = model.snap(crosswind_line(n, d_best, region, wd))
    return PlacementResult(pos, float(best) * model.cell_area_m2, model.evaluations - ev0,
                           time.perf_counter() - t0, "line", wd, d_best,
                           {"plateau_m": [float(ds[first]), float(ds[last])]})


# --- 2N-D: free placement ---------------------------------------------------------------------
def _random_cloud(model: CoverageModel, n: int, rng: np.random.Generator) -> np.ndarray:
    """N random cells in a box at the downwind edge sized from one sensor's footprint."""
    g = model.grid
    box = model.sensor_box(1)
    c_lo, c_hi, d_lo, d_hi = box if box is not None else (-1, 1, -1, 1)
    depth = max(1, c_hi - c_lo)
    width = max(1, d_hi - d_lo)
    centre = model.cell_indices(crosswind_line(1, 0.0, model.region_m, model.wind_dir_rad))[0]
    span_cross = min(g.ny, n * width)  # room for N footprints side by side
    span_along = min(g.nx, depth)
    u = np.array(model.wind_unit)
    nrm = np.array([-u[1], u[0]])
    a = rng.uniform(-span_along, 0, n)  # upwind of the downwind edge
    b = rng.uniform(-span_cross / 2, span_cross / 2, n)
    pts = centre[None, :] + a[:, None] * u[None, :] + b[:, None] * nrm[None, :]
    idx = np.rint(pts).astype(np.int64)
    idx[:, 0] = np.clip(idx[:, 0], 0, g.nx - 1)
    idx[:, 1] = np.clip(idx[:, 1], 0, g.ny - 1)
    return idx


class _Placement:
    """Sensors as cells plus the running sum of their log(1 - P) over the grid."""

    def __init__(self, model: CoverageModel, idx: np.ndarray):
        self.model = model
        self.idx = np.array(idx, dtype=np.int64)
        self.acc = model.log_miss_map((self.idx + 0.5) * model.cell_m)
        self.cells = self._count(self.idx, self.acc)

    def _count(self, idx, acc) -> int:
        rect = self.model._bounding_rect(idx)
        self.model.evaluations += 1
        if rect is None:
            return 0
        x0, x1, y0, y1 = rect
        return int(np.count_nonzero(acc[x0:x1, y0:y1] < self.model.log_miss_threshold))

    def trial(self, i: int, new: tuple[int, int]) -> int:
        """Covered cells if sensor i moved to cell `new` (nothing is changed)."""
        m = self.model
        idx = self.idx.copy()
        idx[i] = new
        rect = m._bounding_rect(idx)
        m.evaluations += 1
        if rect is None:
            return 0
        x0, x1, y0, y1 = rect
        ox, oy = self.idx[i]
        a = self.acc[x0:x1, y0:y1] - m.kernel_slice(int(ox), int(oy), x0, x1, y0, y1)
        a += m.kernel_slice(int(new[0]), int(new[1]), x0, x1, y0, y1)
        return int(np.count_nonzero(a < m.log_miss_threshold))

    def move(self, i: int, new: tuple[int, int]) -> None:
        self.idx[i] = new
        # Rebuild from scratch so rounding never drifts; the count is then exact.
        self.acc = self.model.log_miss_map((self.idx + 0.5) * self.model.cell_m)
        self.cells = self._count(self.idx, self.acc)


def _compass(model: CoverageModel, idx: np.ndarray, max_step_cells: int, max_sweeps: int = 40) -> _Placement:
    g = model.grid
    state = _Placement(model, idx)
    step = max(1, int(max_step_cells))
    while True:
        for _ in range(max_sweeps):
            improved = False
            for i in range(len(state.idx)):
                for dx, dy in ((step, 0), (-step, 0), (0, step), (0, -step)):
                    nx_, ny_ = int(state.idx[i, 0] + dx), int(state.idx[i, 1] + dy)
                    if not (0 <= nx_ < g.nx and 0 <= ny_ < g.ny):
                        continue
                    c = state.trial(i, (nx_, ny_))
                    if c > state.cells:
                        state.move(i, (nx_, ny_))
                        improved = True
            if not improved:
                break
        if step == 1:
            return state
        step //= 2


def optimize_free(
    model: CoverageModel,
    n_sensors: int,
    method: str = "global",
    starts: int = 6,
    seed: int = 0,
    seed_with_line: bool = True,
    initial=None,
    max_evaluations: int = 20000,
) -> PlacementResult:
    """Maximise cover(S) over the 2N coordinates of N sensors inside the region.

    method="powell": scipy Powell with bounds from `initial` (or one random cloud), as in the paper.
    method="global": compass search from `starts` random clouds (and the line optimum when
    seed_with_line), keeping the best. The same seed gives the same result.
    """
    n = _check_n(n_sensors)
    if method not in ("global", "powell"):
        raise ConfigError("method", method, "expected 'global' or 'powell'")
    if isinstance(starts, bool) or int(starts) < 1:
        raise ConfigError("starts", starts, "must be an integer >= 1")
    t0 = time.perf_counter()
    ev0 = model.evaluations
    rng = np.random.default_rng(seed)
    h = model.cell_m
    w, hgt = model.region_m

    if method == "powell":
        x0 = model.snap(initial) if initial is not None else (_random_cloud(model, n, rng) + 0.5) * h
        if len(x0) != n:
            raise ConfigError("initial", initial, f"must hold {n} positions")

        def objective(flat):
            return -float(model.coverage_cells(np.clip(flat.reshape(n, 2), 0, [w, hgt])))

        res = minimize(objective, x0.ravel(), method="Powell", bounds=[(0.0, w), (0.0, hgt)] * n,
                       options={"xtol": h / 2, "ftol": 1e-12, "maxfev": max_evaluations})
        pos = model.snap(np.clip(res.x.reshape(n, 2), 0, [w, hgt]))
        return PlacementResult(pos, model.coverage_m2(pos), model.evaluations - ev0,
                               time.perf_counter() - t0, "powell", model.wind_dir_rad,
                               extra={"start": "random" if initial is None else "given"})

    box = model.sensor_box(1)
    footprint = max(box[1] - box[0], box[3] - box[2]) if box is not None else 4
    max_step = 2 ** int(math.ceil(math.log2(max(2, footprint // 2))))
    candidates: list[tuple[str, np.ndarray]] = []
    if initial is not None:
        candidates.append(("given", model.cell_indices(initial)))
    if seed_with_line:
        line = optimize_line(model, n)
        candidates.append(("line", model.cell_indices(line.positions)))
    for s in range(int(starts)):
        candidates.append((f"random{s}", _random_cloud(model, n, rng)))
    best = None
    best_start = None
    per_start = []
    for name, idx in candidates:
        state = _compass(model, idx, max_step)
        per_start.append({"start": name, "coverage_m2": state.cells * model.cell_area_m2})
        if best is None or state.cells > best.cells:
            best, best_start = state, name
        if model.evaluations - ev0 > max_evaluations * len(candidates):
            break
    pos = (best.idx + 0.5) * h
    return PlacementResult(pos, best.cells * model.cell_area_m2, model.evaluations - ev0,
                           time.perf_counter() - t0, "global", model.wind_dir_rad,
                           extra={"best_start": best_start, "starts": per_start})
