"""The coverage model's prediction for a campaign configuration: section 2 applied to section 4.

A configuration's ideal formation (the formations table's `layout`) stands with its centroid at
the release point; a source is drawn uniformly over the source region (swarm.source_region, in the
wind frame around that point). Each rule of swarmd.rules then has a predicted success rate, the
share of the region's sources it detects, computed with the coverage model of swarmd.science:

* fused: the share of region cells covered by eq 6 (eqs 2, 3 and the threshold S_th);
* per-robot: the share covered by some sensor alone (eq 4 for each sensor, their union);
* any-robot: the mean over the region of the probability that some sensor detects at least once
  in the window's samples, 1 - prod_i (1 - P_i)^M with M = time_limit_s / dt.

`footprint(...)` is the region (relative to the centroid) where a formation's fused or per-robot
coverage lies: `swarm trials check` and `run` refuse a source region that does not contain every
configuration's footprint (the measured rate would then be the share of a clipped footprint).
Everything here evaluates the model through swarmd.science.coverage; nothing re-derives eqs 1-7.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from swarmd.control import formations
from swarmd.errors import ConfigError
from swarmd.science.coverage import CoverageModel
from swarmd.science.detection import detection_probability

CELL_M = 0.1
#: margin (m) a footprint gets on every side when the grid around it is laid out
_PAD_M = 1.0


def relaxed_layout(formation: str, n: int, d1: float) -> np.ndarray:
    """Where a formation's own forces settle n robots (default gains, every robot seeing every
    other, wind along +x): relaxed by the brain's formation forces from a triangular lattice of
    side D1 (deterministic). The hyperball's layout: 10 robots settle with nearest neighbours at
    0.74 D1, 5 at 0.87 D1, 3 in a triangle of side D1."""
    from swarmd.control.brain import swarm_formation_forces
    from swarmd.control.params import ControlParams
    from swarmd.law import EQ9

    n = int(n)
    if n < 2:
        return np.zeros((n, 2))
    r = int(math.ceil(math.sqrt(n))) + 2
    i, j = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1))
    pts = np.column_stack([(i + 0.5 * j).ravel(), (j * math.sqrt(3) / 2).ravel()])
    order = np.lexsort((pts[:, 1], pts[:, 0], np.round(np.hypot(pts[:, 0], pts[:, 1]), 9)))
    pos = pts[order[:n]] * d1
    params = ControlParams(formation=formation, d1_m=float(d1))
    for _ in range(4000):
        step = np.clip(0.002 * d1 * swarm_formation_forces(pos, np.array([1.0, 0.0]), params, EQ9),
                       -0.01 * d1, 0.01 * d1)
        pos = pos + step
        if np.abs(step).max() < 1e-7 * d1:
            break
    return pos


@lru_cache(maxsize=256)
def _layout(formation: str, n: int, d1: float) -> np.ndarray:
    """The ideal layout, wind frame (along downwind, across to the left), centroid at 0."""
    f = formations.get(formation)
    lay = relaxed_layout(formation, n, d1) if f.layout is None else f.layout(int(n), float(d1))
    lay = np.asarray(lay, dtype=float).reshape(-1, 2)
    return lay - lay.mean(axis=0)


def layout(formation: str, n: int, d1: float) -> np.ndarray:
    return _layout(formation, int(n), round(float(d1), 9)).copy()


@lru_cache(maxsize=64)
def _reach(wind_mps: float, stability: str, k: float, q_gps: float, level: float) -> tuple[float, float]:
    """(length upwind, half-width across) of the region where one sensor's eq 2 exceeds `level`."""
    x = np.geomspace(0.01, 2000.0, 20000)
    p0 = np.asarray(detection_probability(x, np.zeros_like(x), wind_mps, stability, k, q_gps))
    above = p0 > level
    if not above.any():
        return 0.0, 0.0
    length = float(x[above].max())
    from swarmd.science.dispersion import sigma_y_m

    sy = sigma_y_m(x[above], stability)
    half = float(np.max(sy * np.sqrt(2.0 * np.log(np.maximum(p0[above] / level, 1.0)))))
    return length, half


class Prediction:
    """The model of one configuration: wind, class, k, Q, S_th, the layout, the window."""

    def __init__(self, formation: str, n: int, d1: float, *, wind_mps: float, stability: str, k: float,
                 q_gps: float, s_th: float, window_samples: int, region=None):
        self.positions = layout(formation, n, d1)
        self.s_th = float(s_th)
        self.window_samples = int(window_samples)
        # the grid: every cell where some sensor has P > S_th / N (beyond it nothing is covered,
        # swarmd.science.coverage), around the layout, and the whole source region (the any-robot
        # rule detects small P too)
        length, half = _reach(float(wind_mps), stability, float(k), float(q_gps), self.s_th / max(1, n))
        along, across = self.positions[:, 0], self.positions[:, 1]
        x_lo = along.min() - length - _PAD_M
        x_hi = along.max() + _PAD_M
        y_lo = across.min() - half - _PAD_M
        y_hi = across.max() + half + _PAD_M
        if region is not None:
            (u0, u1), (c0, c1) = region
            x_lo, x_hi = min(x_lo, -u1 - _PAD_M), max(x_hi, -u0 + _PAD_M)
            y_lo, y_hi = min(y_lo, c0 - _PAD_M), max(y_hi, c1 + _PAD_M)
        self._set_grid(x_lo, x_hi, y_lo, y_hi, wind_mps, stability, k, q_gps)

    def _set_grid(self, x_lo, x_hi, y_lo, y_hi, wind_mps, stability, k, q_gps) -> None:
        nx = int(math.ceil((x_hi - x_lo) / CELL_M))
        ny = int(math.ceil((y_hi - y_lo) / CELL_M))
        self.origin = np.array([x_lo, y_lo])
        self.model = CoverageModel(float(wind_mps), stability, float(k), float(q_gps), self.s_th, CELL_M,
                                   (nx * CELL_M, ny * CELL_M))
        xs, ys = self.model.grid.centres_m()
        # cell centres as source offsets from the centroid: upwind distance, across (wind frame)
        self.upwind = -(xs + x_lo)
        self.across = ys + y_lo
        sensors = self.positions - self.origin
        self.fused = self.model.covered_mask(sensors)
        single = np.zeros_like(self.fused)
        for p in sensors:  # eq 4, sensor by sensor (eq 6 with one sensor)
            single |= self.model.covered_mask([p])
        self.single = single
        self.log_miss = self.model.log_miss_map(sensors)

    def footprint(self) -> tuple[float, float, float, float] | None:
        """(upwind lo, upwind hi, across lo, across hi) (m) of the cells fused or per-robot coverage
        reaches, relative to the centroid; None if nothing is covered."""
        covered = self.fused | self.single
        if not covered.any():
            return None
        ix, iy = np.nonzero(covered)
        h = CELL_M / 2
        return (float(self.upwind[ix].min() - h), float(self.upwind[ix].max() + h),
                float(self.across[iy].min() - h), float(self.across[iy].max() + h))

    def rates(self, upwind_m, crosswind_m) -> dict[str, float]:
        """Each rule's predicted success rate for a source uniform over the region (wind frame,
        relative to the centroid). The grid must hold the region (`prediction` builds it so);
        outside the footprint no cell is covered by the fused or per-robot rule."""
        u0, u1 = (float(v) for v in upwind_m)
        c0, c1 = (float(v) for v in crosswind_m)
        area = (u1 - u0) * (c1 - c0)
        if area <= 0:
            raise ConfigError("source_region", [list(upwind_m), list(crosswind_m)], "has no area")
        inx = (self.upwind >= u0) & (self.upwind < u1)
        iny = (self.across >= c0) & (self.across < c1)
        cell = CELL_M * CELL_M
        sub = np.ix_(inx, iny)
        any_p = -np.expm1(self.window_samples * self.log_miss[sub])
        return {
            "fused": float(self.fused[sub].sum() * cell / area),
            "per-robot": float(self.single[sub].sum() * cell / area),
            "any-robot": float(any_p.sum() * cell / area),
        }


def _world_numbers(params: dict) -> dict:
    """wind, class, k, Q and dt of a planned trial's world (the simulator's WorldConfig)."""
    from sim.config import WorldConfig

    cfg = WorldConfig.model_validate(params["world"])
    return {"wind_mps": float(cfg.wind.speed_mps), "stability": cfg.plume.stability, "k": float(cfg.plume.k),
            "q_gps": float(cfg.plume.release_gps), "dt": float(cfg.dt)}


@lru_cache(maxsize=512)
def _prediction(formation, n, d1, wind_mps, stability, k, q_gps, s_th, samples, region) -> Prediction:
    return Prediction(formation, n, d1, wind_mps=wind_mps, stability=stability, k=k, q_gps=q_gps, s_th=s_th,
                      window_samples=samples, region=region)


def prediction(spec, config) -> Prediction:
    """The model of one configuration of a campaign (swarmd.supervisor.plan.Configuration)."""
    from swarmd.supervisor.plan import trial_params

    w = _world_numbers(trial_params(spec, config))
    samples = int(round(spec.trial.time_limit_s / w["dt"]))
    sr = spec.swarm.source_region
    region = None if sr is None else (tuple(sr.upwind_m), tuple(sr.crosswind_m))
    return _prediction(config.formation, int(config.robots), round(float(config.d1_m), 9), w["wind_mps"],
                       w["stability"], w["k"], w["q_gps"], float(spec.trial.s_th), samples, region)


def expected(spec, config) -> dict[str, float] | None:
    """Each rule's predicted rate for a configuration over the spec's source region (None without one)."""
    sr = spec.swarm.source_region
    if sr is None:
        return None
    return prediction(spec, config).rates(sr.upwind_m, sr.crosswind_m)


def campaign_footprint(spec) -> tuple[float, float, float, float] | None:
    """The smallest region (upwind lo, hi, across lo, hi; m, around the release point) holding every
    configuration's footprint."""
    from swarmd.supervisor.plan import configurations

    boxes = [b for b in (prediction(spec, c).footprint() for c in configurations(spec)) if b is not None]
    if not boxes:
        return None
    b = np.array(boxes)
    return float(b[:, 0].min()), float(b[:, 1].max()), float(b[:, 2].min()), float(b[:, 3].max())


def check_source_region(spec) -> None:
    """ConfigError unless swarm.source_region holds every configuration's footprint by the model."""
    sr = spec.swarm.source_region
    if sr is None:
        return
    fp = campaign_footprint(spec)
    if fp is None:
        return
    u0, u1 = sr.upwind_m
    c0, c1 = sr.crosswind_m
    if fp[0] < u0 or fp[1] > u1 or fp[2] < c0 or fp[3] > c1:
        raise ConfigError("swarm.source_region", sr.model_dump(),
                          f"does not hold every formation's footprint by the model (upwind_m = [{fp[0]:.2f}, "
                          f"{fp[1]:.2f}], crosswind_m = [{fp[2]:.2f}, {fp[3]:.2f}]): sources outside it would go "
                          "unscored and the rates would be those of clipped footprints")
