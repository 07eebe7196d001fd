"""An intermittent filament (puff) plume after Farrell et al. (2002).

Puffs leave the source at release_rate_hz, each carrying puff_mass_g (by default Q / rate, so
the mean release equals plume.release_gps). Every step each puff centre p moves by
    dp = (wind + m(t)) dt + sqrt(2 D dt) xi
where m(t) is a spatially uniform meander velocity (two independent Ornstein-Uhlenbeck
components with standard deviation meander_std_mps and correlation time meander_tau_s: the
large eddies that make the whole plume snake) and the last term is each puff's own random walk
(relative dispersion, diffusivity D). A puff's radius (standard deviation) grows as
    r(age)^2 = r0^2 + growth_m2ps * age.
The concentration is the sum of 3-D Gaussian puff profiles seen in the puff's own horizontal
plane (the sensors are at source height):
    c(q) = sum_i m_i / ((2 pi)^(3/2) r_i^3) exp(-|q - p_i|^2 / (2 r_i^2)),
cut to exactly 0 beyond cutoff_sigmas radii, so a sensor between puffs reads clean air.
Puffs that leave the arena are dropped; at most max_puffs live (the oldest go first).
"""

from __future__ import annotations

import math

import numpy as np

from sim.plumes.base import Plume

_NORM3 = (2.0 * math.pi) ** 1.5


class FilamentPlume(Plume):
    def __init__(self, source_xy, release_gps: float, bounds: tuple[float, float, float, float],
                 release_rate_hz: float = 10.0, puff_mass_g: float | None = None,
                 initial_radius_m: float = 0.05, growth_m2ps: float = 0.01,
                 meander_std_mps: float = 0.25, meander_tau_s: float = 3.0,
                 diffusivity_m2ps: float = 0.005, max_puffs: int = 3000, cutoff_sigmas: float = 3.0):
        self.source_xy = np.asarray(source_xy, dtype=float)
        self.rate = float(release_rate_hz)
        self.mass = float(puff_mass_g) if puff_mass_g is not None else float(release_gps) / self.rate
        self.r0_2 = float(initial_radius_m) ** 2
        self.growth = float(growth_m2ps)
        self.meander_std = float(meander_std_mps)
        self.meander_tau = float(meander_tau_s)
        self.diff = float(diffusivity_m2ps)
        self.max_puffs = int(max_puffs)
        self.cutoff2 = float(cutoff_sigmas) ** 2
        self.bounds = tuple(float(b) for b in bounds)  # xmin, xmax, ymin, ymax
        self.reset(np.random.default_rng(0))

    @classmethod
    def from_config(cls, cfg, bounds=(0.0, 30.0, 0.0, 40.0)) -> "FilamentPlume":
        f = cfg.filament
        return cls(cfg.source_xy, cfg.release_gps, bounds, f.release_rate_hz, f.puff_mass_g,
                   f.initial_radius_m, f.growth_m2ps, f.meander_std_mps, f.meander_tau_s,
                   f.diffusivity_m2ps, f.max_puffs, f.cutoff_sigmas)

    @property
    def n_puffs(self) -> int:
        return len(self.pos)

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        self.pos = np.empty((0, 2))
        self.age = np.empty(0)
        self._due = 0.0  # fractional puffs owed to the release schedule
        self.meander = self.meander_std * rng.standard_normal(2)  # stationary start

    def step(self, t: float, dt: float, wind: np.ndarray) -> None:
        rng = self._rng
        a = math.exp(-dt / self.meander_tau)
        self.meander = a * self.meander + self.meander_std * math.sqrt(1 - a * a) * rng.standard_normal(2)
        adv = np.asarray(wind, dtype=float) + self.meander
        n = len(self.pos)
        if n:
            jitter = math.sqrt(2.0 * self.diff * dt) * rng.standard_normal((n, 2))
            self.pos = self.pos + adv * dt + jitter
            self.age = self.age + dt
        # release: new puffs appear along the first part of the step's path so a fast wind
        # leaves an even string of puffs instead of a clump per step
        self._due += self.rate * dt
        k = int(self._due)
        self._due -= k
        if k:
            frac = (np.arange(k) + 0.5) / k  # fraction of dt each new puff has travelled
            new = self.source_xy + frac[:, None] * adv * dt
            self.pos = np.vstack([self.pos, new])
            self.age = np.concatenate([self.age, frac * dt])
        xmin, xmax, ymin, ymax = self.bounds
        keep = ((self.pos[:, 0] >= xmin) & (self.pos[:, 0] <= xmax)
                & (self.pos[:, 1] >= ymin) & (self.pos[:, 1] <= ymax))
        if not keep.all():
            self.pos, self.age = self.pos[keep], self.age[keep]
        if len(self.pos) > self.max_puffs:
            self.pos, self.age = self.pos[-self.max_puffs:], self.age[-self.max_puffs:]

    def _radius2(self) -> np.ndarray:
        return self.r0_2 + self.growth * self.age

    def concentration(self, xy: np.ndarray) -> np.ndarray:
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        if len(self.pos) == 0:
            return np.zeros(len(xy))
        r2 = self._radius2()
        amp = self.mass / (_NORM3 * r2**1.5)
        out = np.empty(len(xy))
        chunk = max(1, 2_000_000 // len(self.pos))
        for s in range(0, len(xy), chunk):
            q = xy[s : s + chunk]
            d2 = ((q[:, None, :] - self.pos[None]) ** 2).sum(-1) / r2[None]
            out[s : s + chunk] = np.where(d2 < self.cutoff2, amp * np.exp(-0.5 * d2), 0.0).sum(1)
        return out

    def grid(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Separable sum over puffs, Gy^T diag(amp) Gx: fast pictures (no radial cutoff here)."""
        xs = np.asarray(xs, dtype=float)
        ys = np.asarray(ys, dtype=float)
        if len(self.pos) == 0:
            return np.zeros((len(ys), len(xs)))
        r2 = self._radius2()
        amp = self.mass / (_NORM3 * r2**1.5)
        out = np.zeros((len(ys), len(xs)))
        step = 500
        for s in range(0, len(self.pos), step):
            p, rr, aa = self.pos[s : s + step], r2[s : s + step], amp[s : s + step]
            dx2 = (xs[None, :] - p[:, :1]) ** 2 / rr[:, None]  # (P, nx)
            dy2 = (ys[None, :] - p[:, 1:]) ** 2 / rr[:, None]  # (P, ny)
            gx = np.exp(-0.5 * dx2)
            gy = np.exp(-0.5 * dy2) * aa[:, None]
            out += gy.T @ gx
        return out
