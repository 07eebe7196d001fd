"""The paper's Gaussian plume: mean concentration of eq 1 with Briggs sigmas (Table 1), and
instantaneous readings drawn from the patch-detection probability of eq 2.

Both equations come from swarmd.science (dispersion: Table 1 and eq 1; detection: eq 2), so the
world and the offline science use one implementation. With the sensor at the source height the
vertical term of eq 1 is 1:
    C(x, y) = Q / (2 pi U sy(x) sz(x)) exp(-y^2 / (2 sy(x)^2))          (eq 1, z = z0)
where x is the distance downwind of the source along the current wind and y the cross-wind
offset; C = 0 upwind (x <= 0). Eq 2 is P = clip(k C, 0, 1). A reading shows an odour patch with
probability P and clean air (0) otherwise. A patch shows the concentration max(C, 1/k): then the
mean over many readings equals C wherever P < 1 (P * 1/k = C), and where P saturates every
reading shows C itself.
Eq 1 diverges at the source and in still air, so x is floored at min_downwind_m and U at
min_speed_mps (documented in docs/world.md).

The model is stateless but for the wind it is oriented along, so one object serves a batch of
trials: the `*_batch` methods take positions (B, N, 2) and one wind per trial (B, 2); the plain
methods are the one-trial case.
"""

from __future__ import annotations

import numpy as np

from sim.plumes.base import Plume
from swarmd.science.coverage import DEFAULT_K_M3PG
from swarmd.science.detection import detection_probability
from swarmd.science.dispersion import parse_stability, sigma_y_m, sigma_z_m


class GaussianPlume(Plume):
    batched = True

    def __init__(self, source_xy, release_gps: float = 0.01, stability: str = "E-F", k: float = DEFAULT_K_M3PG,
                 min_downwind_m: float = 0.1, min_speed_mps: float = 0.1):
        self.source_xy = np.asarray(source_xy, dtype=float)
        self.q = float(release_gps)
        self.stability = parse_stability(stability)
        self.k = float(k)
        self.min_x = float(min_downwind_m)
        self.min_u = float(min_speed_mps)
        self._wind = np.array([1.0, 0.0])

    @classmethod
    def from_config(cls, cfg) -> "GaussianPlume":
        return cls(cfg.source_xy, cfg.release_gps, cfg.stability, cfg.k, cfg.min_downwind_m,
                   cfg.min_speed_mps)

    def reset(self, rng: np.random.Generator) -> None:
        self._wind = np.array([1.0, 0.0])

    def step(self, t: float, dt: float, wind: np.ndarray) -> None:
        self._wind = np.asarray(wind, dtype=float).copy()

    def set_wind(self, wind: np.ndarray) -> None:
        """Orient the (stateless) plume along `wind` without advancing time."""
        self._wind = np.asarray(wind, dtype=float).copy()

    # ---- batch: positions (B, N, 2), winds (B, 2)

    def _unit(self, wind):
        """(unit wind directions (B, 2), speeds floored at min_speed_mps (B, 1))."""
        wind = np.asarray(wind, dtype=float).reshape(-1, 2)
        speed = np.hypot(wind[:, 0], wind[:, 1])[:, None]
        e = np.where(speed > 0, wind / np.where(speed > 0, speed, 1.0), np.array([1.0, 0.0]))
        return e, np.maximum(speed, self.min_u)

    def plume_frame_batch(self, xy, wind):
        """(downwind (B, N), cross-wind (B, N), U (B, 1)) of points relative to the source."""
        e, u = self._unit(wind)
        d = np.asarray(xy, dtype=float) - self.source_xy
        down = d[..., 0] * e[:, None, 0] + d[..., 1] * e[:, None, 1]
        cross = d[..., 1] * e[:, None, 0] - d[..., 0] * e[:, None, 1]
        return down, cross, u

    def concentration_batch(self, xy, wind) -> np.ndarray:
        """Mean concentration C of eq 1 at the source height (g/m^3), (B, N); 0 upwind."""
        down, cross, u = self.plume_frame_batch(xy, wind)
        xe = np.maximum(down, self.min_x)
        sy = sigma_y_m(xe, self.stability)
        sz = sigma_z_m(xe, self.stability)
        c = self.q / (2 * np.pi * u * sy * sz) * np.exp(-(cross**2) / (2 * sy**2))  # eq 1
        return np.where(down > 0, c, 0.0)

    def detection_probability_batch(self, xy, wind) -> np.ndarray:
        """P of eq 2 at each point, (B, N): k C clipped to [0, 1], 0 upwind."""
        down, cross, u = self.plume_frame_batch(xy, wind)
        p = detection_probability(np.maximum(down, self.min_x), cross, u, self.stability, self.k, self.q)
        return np.where(down > 0, p, 0.0)

    def detection_probability_from(self, sources, xy, wind) -> np.ndarray:
        """P of eq 2 at points xy (M, 2) for a source at each of `sources` (K, 2) instead of this
        plume's own, under one wind (2,): (K, M). The same model, moved: what a sensor at xy would
        detect from a virtual source (sim/trial.py scores recorded formations with it)."""
        e, u = self._unit(wind)
        e, u = e[0], float(u[0, 0])
        d = np.asarray(xy, dtype=float).reshape(1, -1, 2) - np.asarray(sources, dtype=float).reshape(-1, 1, 2)
        down = d[..., 0] * e[0] + d[..., 1] * e[1]
        cross = d[..., 1] * e[0] - d[..., 0] * e[1]
        p = detection_probability(np.maximum(down, self.min_x), cross, u, self.stability, self.k, self.q)
        return np.where(down > 0, p, 0.0)

    def sample_batch(self, xy, wind, uniforms) -> np.ndarray:
        """One reading per point, (B, N): an odour patch with probability P (eq 2), else clean air."""
        c = self.concentration_batch(xy, wind)
        hit = np.asarray(uniforms) < self.detection_probability_batch(xy, wind)
        return np.where(hit, np.maximum(c, 1.0 / self.k), 0.0)

    # ---- one trial: points (K, 2), the current wind

    def _one(self, xy) -> np.ndarray:
        return np.atleast_2d(np.asarray(xy, dtype=float))[None]

    def plume_frame(self, xy):
        """(downwind (K,), cross-wind (K,), U) of points relative to the source and current wind."""
        down, cross, u = self.plume_frame_batch(self._one(xy), self._wind)
        return down[0], cross[0], float(u[0, 0])

    def concentration(self, xy: np.ndarray) -> np.ndarray:
        return self.concentration_batch(self._one(xy), self._wind)[0]

    def detection_probability(self, xy: np.ndarray) -> np.ndarray:
        return self.detection_probability_batch(self._one(xy), self._wind)[0]

    def sample(self, xy: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        return self.sample_batch(self._one(xy), self._wind, np.asarray(uniforms)[None])[0]
