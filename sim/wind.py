"""Wind: a uniform air velocity with an optional slow meander of its direction.

The meander is an Ornstein-Uhlenbeck (coloured, low-pass) process n(t) with unit variance and
correlation time tau; the direction is theta(t) = direction_rad + meander_amplitude_rad * n(t).
It is updated with the exact discretisation n <- a n + sqrt(1 - a^2) xi, a = exp(-dt / tau),
so its statistics do not depend on dt. Direction is where the air moves TO (world frame, CCW).
"""

from __future__ import annotations

import math

import numpy as np


class Wind:
    def __init__(self, speed_mps: float, direction_rad: float, meander_amplitude_rad: float = 0.0,
                 meander_tau_s: float = 20.0):
        self.speed = float(speed_mps)
        self.mean_direction = float(direction_rad)
        self.amplitude = float(meander_amplitude_rad)
        self.tau = float(meander_tau_s)
        self._n = 0.0
        self._rng: np.random.Generator | None = None

    @classmethod
    def from_config(cls, cfg) -> "Wind":
        return cls(cfg.speed_mps, cfg.direction_rad, cfg.meander_amplitude_rad, cfg.meander_tau_s)

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        # start the meander in its stationary distribution so t = 0 is not special
        self._n = float(rng.standard_normal()) if self.amplitude > 0 else 0.0

    def step(self, dt: float) -> None:
        if self.amplitude <= 0:
            return
        a = math.exp(-dt / self.tau)
        self._n = a * self._n + math.sqrt(1.0 - a * a) * float(self._rng.standard_normal())

    @property
    def direction(self) -> float:
        """Current direction the air moves to (rad)."""
        return self.mean_direction + self.amplitude * self._n

    @property
    def vector(self) -> np.ndarray:
        """Current uniform air velocity [wx, wy] (m/s)."""
        th = self.direction
        return np.array([self.speed * math.cos(th), self.speed * math.sin(th)])

    def at(self, xy: np.ndarray) -> np.ndarray:
        """(K, 2) air velocity at each point (uniform over the arena)."""
        xy = np.atleast_2d(xy)
        return np.broadcast_to(self.vector, (len(xy), 2)).copy()
