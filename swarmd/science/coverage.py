"""Binary coverage of N gas sensors over a rectangular region (eqs 4-7) and its fast evaluator.

The region [0, W] x [0, H] m is split into square cells of side h; the cell centres are the
candidate source positions (the paper's points of interest). As in the paper, a sensor at (x, y)
stands for the grid cell that contains it, so it sits at that cell's centre.

Fast evaluation. Eq 2 depends only on the offset between sensor and source, so the field
log(1 - P) of one sensor is a fixed kernel over cell offsets, computed once per model. A
placement is evaluated by adding one slice of that kernel per sensor (eq 3 in log form:
log(1 - P_N) = sum_i log(1 - P_i)) and thresholding (eq 6). Only a bounding box is summed:
a covered cell needs 1 - prod(1 - P_i) > S_th, and since 1 - prod(1 - P_i) <= sum P_i <= N max P_i,
some sensor must have P_i > S_th / N there. Cells outside every sensor's {P > S_th/N} box are
therefore uncovered, and the count is exact, not approximate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from swarmd.errors import ConfigError
from swarmd.science.detection import combined_probability, detection_probability, log_detection_probability
from swarmd.science.dispersion import parse_stability

#: Sensitivity k in m^3/g (for Q in g/s). 50 gives the smallest mean squared difference between
#: our sweep's mean optimal spacing and the paper's eq 9 (python -m swarmd.science.calibrate);
#: see docs/science.md.
DEFAULT_K_M3PG = 50.0
#: The value printed in section 2.3 of the paper (k = 1e5); taken literally it does not reproduce Figs 7-9.
PAPER_K_M3PG = 1e5
DEFAULT_Q_GPS = 0.01
DEFAULT_S_TH = 0.35
DEFAULT_CELL_M = 0.1
DEFAULT_REGION_M = (50.0, 50.0)

# P is capped just below 1 inside the log kernel so log(1 - P) stays finite (sums and
# differences of kernels never meet -inf - -inf). Any cell with P >= this cap is covered
# either way, as long as S_th is below it.
_P_CAP = 1.0 - 1e-12


def _positive(field_name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(field_name, value, "must be a number") from None
    if not math.isfinite(v) or v <= 0:
        raise ConfigError(field_name, value, "must be a finite number > 0")
    return v


@dataclass(frozen=True)
class Grid:
    """Cells of side cell_m over [0, width_m] x [0, height_m]; arrays are indexed [ix, iy]."""

    cell_m: float
    nx: int
    ny: int

    @property
    def width_m(self) -> float:
        return self.nx * self.cell_m

    @property
    def height_m(self) -> float:
        return self.ny * self.cell_m

    def centres_m(self) -> tuple[np.ndarray, np.ndarray]:
        """1-D arrays of the cell-centre x and y coordinates (m)."""
        h = self.cell_m
        return (np.arange(self.nx) + 0.5) * h, (np.arange(self.ny) + 0.5) * h


class CoverageModel:
    """The paper's binary coverage (eqs 4-7) for one set of conditions.

    wind_mps      mean wind speed U (m/s), > 0
    stability     Table 1 class: 'A-B', 'C', 'D' or 'E-F'
    k             sensor sensitivity (m^3/g, with Q in g/s); see DEFAULT_K_M3PG
    q_gps         source release rate Q (g/s)
    s_th          detection-probability threshold S_th (dimensionless, 0 < S_th < 1)
    cell_m        grid cell side h (m); must divide the region
    region_m      (W, H) of the region [0, W] x [0, H] (m)
    wind_dir_rad  direction the wind blows towards, CCW from +x (rad); 0 = along +x
    """

    def __init__(
        self,
        wind_mps: float,
        stability: str = "E-F",
        k: float = DEFAULT_K_M3PG,
        q_gps: float = DEFAULT_Q_GPS,
        s_th: float = DEFAULT_S_TH,
        cell_m: float = DEFAULT_CELL_M,
        region_m: tuple[float, float] = DEFAULT_REGION_M,
        wind_dir_rad: float = 0.0,
    ):
        self.wind_mps = _positive("wind_mps", wind_mps)
        self.stability = parse_stability(stability)
        self.k = _positive("k", k)
        self.q_gps = _positive("q_gps", q_gps)
        s = _positive("s_th", s_th)
        if s >= _P_CAP:
            raise ConfigError("s_th", s_th, "must be < 1 (it is a probability threshold)")
        self.s_th = s
        self.cell_m = _positive("cell_m", cell_m)
        try:
            w, hgt = (float(v) for v in region_m)
        except (TypeError, ValueError):
            raise ConfigError("region_m", region_m, "must be two numbers W,H in m") from None
        w = _positive("region_m", w) if math.isfinite(w) and w > 0 else _positive("region_m", region_m)
        hgt = _positive("region_m", hgt) if math.isfinite(hgt) and hgt > 0 else _positive("region_m", region_m)
        nx, ny = round(w / self.cell_m), round(hgt / self.cell_m)
        for n, size in ((nx, w), (ny, hgt)):
            if n < 1 or abs(n * self.cell_m - size) > 1e-6 * max(size, 1.0):
                raise ConfigError("cell_m", cell_m, f"must divide the region {w:g} x {hgt:g} m into whole cells")
        if nx * ny > 25_000_000:
            raise ConfigError("cell_m", cell_m, f"gives {nx} x {ny} cells, too many (max 25e6)")
        self.region_m = (w, hgt)
        try:
            wd = float(wind_dir_rad)
        except (TypeError, ValueError):
            raise ConfigError("wind_dir_rad", wind_dir_rad, "must be a number (rad)") from None
        if not math.isfinite(wd):
            raise ConfigError("wind_dir_rad", wind_dir_rad, "must be finite")
        self.wind_dir_rad = wd
        self.grid = Grid(self.cell_m, nx, ny)
        self.evaluations = 0
        self._boxes: dict[int, tuple[int, int, int, int] | None] = {}

    # --- description -------------------------------------------------------------------------
    def describe(self) -> dict:
        return {
            "wind_mps": self.wind_mps,
            "wind_dir_rad": self.wind_dir_rad,
            "stability": self.stability,
            "k_m3pg": self.k,
            "q_gps": self.q_gps,
            "s_th": self.s_th,
            "cell_m": self.cell_m,
            "region_m": list(self.region_m),
        }

    @property
    def cell_area_m2(self) -> float:
        return self.cell_m**2

    @property
    def wind_unit(self) -> tuple[float, float]:
        return math.cos(self.wind_dir_rad), math.sin(self.wind_dir_rad)

    # --- positions ---------------------------------------------------------------------------
    def check_positions(self, positions) -> np.ndarray:
        """(N, 2) float array of sensor positions (m), or ConfigError naming the bad one."""
        try:
            arr = np.asarray(positions, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError("positions", positions, "must be a list of [x, y] pairs in m") from None
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
            raise ConfigError("positions", positions, "must be a non-empty list of [x, y] pairs in m")
        w, hgt = self.region_m
        tol = 1e-9 * max(w, hgt)
        for i, (x, y) in enumerate(arr):
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ConfigError(f"positions[{i}]", [x, y], "must be finite")
            if not (-tol <= x <= w + tol and -tol <= y <= hgt + tol):
                raise ConfigError(f"positions[{i}]", [float(x), float(y)], f"is outside the region [0, {w:g}] x [0, {hgt:g}] m")
        return arr

    def cell_indices(self, positions) -> np.ndarray:
        """(N, 2) int array: the cell (ix, iy) that holds each sensor."""
        arr = self.check_positions(positions)
        idx = np.floor(arr / self.cell_m).astype(np.int64)
        idx[:, 0] = np.clip(idx[:, 0], 0, self.grid.nx - 1)
        idx[:, 1] = np.clip(idx[:, 1], 0, self.grid.ny - 1)
        return idx

    def snap(self, positions) -> np.ndarray:
        """Positions moved to the centres of their cells (what the model actually evaluates)."""
        return (self.cell_indices(positions) + 0.5) * self.cell_m

    # --- the offset kernel -------------------------------------------------------------------
    def _offset_probability(self, dx_src_minus_sensor_m, dy_src_minus_sensor_m, log: bool):
        """Eq 2 for sources at the given offsets from a sensor (source - sensor, m)."""
        cx, sx = self.wind_unit
        # Vector from source to sensor, split into downwind and cross-wind parts.
        vx, vy = -dx_src_minus_sensor_m, -dy_src_minus_sensor_m
        downwind = vx * cx + vy * sx
        crosswind = -vx * sx + vy * cx
        args = (downwind, crosswind, self.wind_mps, self.stability, self.k, self.q_gps)
        return log_detection_probability(*args) if log else detection_probability(*args)

    @cached_property
    def log_miss_kernel(self) -> np.ndarray:
        """log(1 - P) of one sensor over cell offsets (source - sensor).

        Shape (2nx-1, 2ny-1); entry [c + nx-1, d + ny-1] is for a source c cells along x and
        d cells along y from the sensor's cell.
        """
        g = self.grid
        h = self.cell_m
        cx = np.arange(-(g.nx - 1), g.nx) * h
        cy = np.arange(-(g.ny - 1), g.ny) * h
        logp = self._offset_probability(cx[:, None], cy[None, :], log=True)
        p = np.exp(np.minimum(logp, 0.0))
        return np.log1p(-np.minimum(p, _P_CAP))

    def kernel_slice(self, ix: int, iy: int, x0: int = 0, x1: int | None = None, y0: int = 0, y1: int | None = None):
        """log(1 - P) of a sensor in cell (ix, iy) over grid cells [x0:x1, y0:y1] (a view)."""
        g = self.grid
        x1 = g.nx if x1 is None else x1
        y1 = g.ny if y1 is None else y1
        ox, oy = g.nx - 1 - ix, g.ny - 1 - iy
        return self.log_miss_kernel[ox + x0 : ox + x1, oy + y0 : oy + y1]

    @property
    def log_miss_threshold(self) -> float:
        """A cell is covered (eq 6) when sum_i log(1 - P_i) is below this value."""
        return math.log1p(-self.s_th)

    def sensor_box(self, n_sensors: int) -> tuple[int, int, int, int] | None:
        """Offsets (c_lo, c_hi, d_lo, d_hi), inclusive, where one sensor has P > S_th / N; None if nowhere."""
        n = int(n_sensors)
        if n not in self._boxes:
            mask = self.log_miss_kernel < math.log1p(-self.s_th / n)
            rows = np.flatnonzero(mask.any(axis=1))
            cols = np.flatnonzero(mask.any(axis=0))
            if rows.size == 0:
                self._boxes[n] = None
            else:
                g = self.grid
                self._boxes[n] = (rows[0] - (g.nx - 1), rows[-1] - (g.nx - 1), cols[0] - (g.ny - 1), cols[-1] - (g.ny - 1))
        return self._boxes[n]

    def _bounding_rect(self, idx: np.ndarray) -> tuple[int, int, int, int] | None:
        box = self.sensor_box(len(idx))
        if box is None:
            return None
        c_lo, c_hi, d_lo, d_hi = box
        g = self.grid
        x0 = max(int(idx[:, 0].min()) + c_lo, 0)
        x1 = min(int(idx[:, 0].max()) + c_hi + 1, g.nx)
        y0 = max(int(idx[:, 1].min()) + d_lo, 0)
        y1 = min(int(idx[:, 1].max()) + d_hi + 1, g.ny)
        if x0 >= x1 or y0 >= y1:
            return None
        return x0, x1, y0, y1

    # --- fast evaluator ----------------------------------------------------------------------
    def coverage_cells_idx(self, idx: np.ndarray) -> int:
        """Eq 7 (number of covered cells) for sensors already given as cell indices (N, 2)."""
        self.evaluations += 1
        rect = self._bounding_rect(idx)
        if rect is None:
            return 0
        x0, x1, y0, y1 = rect
        acc = np.zeros((x1 - x0, y1 - y0))
        for ix, iy in idx:
            acc += self.kernel_slice(int(ix), int(iy), x0, x1, y0, y1)
        return int(np.count_nonzero(acc < self.log_miss_threshold))

    def coverage_cells(self, positions) -> int:
        """Eq 7: number of grid cells covered by sensors at `positions` ([[x, y], ...] in m)."""
        return self.coverage_cells_idx(self.cell_indices(positions))

    def coverage_m2(self, positions) -> float:
        """Eq 7 as an area: covered cells times the cell area (m^2)."""
        return self.coverage_cells(positions) * self.cell_area_m2

    def log_miss_map(self, positions) -> np.ndarray:
        """sum_i log(1 - P_i) over the whole grid (shape (nx, ny)), from the kernel."""
        acc = np.zeros((self.grid.nx, self.grid.ny))
        for ix, iy in self.cell_indices(positions):
            acc += self.kernel_slice(int(ix), int(iy))
        return acc

    def probability_map(self, positions) -> np.ndarray:
        """Eq 3 over the whole grid: P(D_N | O at each cell centre), shape (nx, ny)."""
        return -np.expm1(self.log_miss_map(positions))

    def covered_mask(self, positions) -> np.ndarray:
        """Eq 6 over the whole grid (bool, shape (nx, ny))."""
        return self.log_miss_map(positions) < self.log_miss_threshold

    # --- direct evaluator (reference) --------------------------------------------------------
    def direct_probability_map(self, positions) -> np.ndarray:
        """Eq 3 over the whole grid by evaluating eq 2 at every cell for every sensor (slow)."""
        xs, ys = self.grid.centres_m()
        sx, sy = xs[:, None], ys[None, :]
        miss = np.ones((self.grid.nx, self.grid.ny))
        probs = []
        for px, py in self.snap(positions):
            probs.append(self._offset_probability(sx - px, sy - py, log=False))
        return combined_probability(np.stack(probs), axis=0) if probs else 1.0 - miss

    def direct_coverage_cells(self, positions) -> int:
        """Eq 7 via the direct evaluation of eqs 2, 3 and 6 at every cell."""
        return int(np.count_nonzero(self.direct_probability_map(positions) > self.s_th))
