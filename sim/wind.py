"""Wind: a uniform air velocity with an optional slow meander of its direction.

The meander is a smooth coloured-noise process: an Ornstein-Uhlenbeck process n1 (unit variance,
correlation time tau) passed through a first-order low-pass filter of the same time constant,
    n1 <- a n1 + sqrt(1 - a^2) xi,    n2 <- n2 + (1 - a)(n1 - n2),    a = exp(-dt / tau).
The filter makes the direction change smoothly from tick to tick (the OU process alone is rough).
In continuous time n2 has variance 1/2, so the direction is
    theta(t) = direction_rad + meander_amplitude_rad * sqrt(2) * n2(t)
and meander_amplitude_rad is (to within discretisation) the standard deviation of the direction.
The process starts in its stationary distribution, so t = 0 is not special. Direction is where
the air moves TO (world frame, CCW from +x).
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
        self._n1 = 0.0
        self._n2 = 0.0
        self._rng: np.random.Generator | None = None

    @classmethod
    def from_config(cls, cfg) -> "Wind":
        return cls(cfg.speed_mps, cfg.direction_rad, cfg.meander_amplitude_rad, cfg.meander_tau_s)

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        if self.amplitude > 0:
            z1, z2 = rng.standard_normal(2)
            self._n1 = float(z1)
            self._n2 = float(0.5 * z1 + 0.5 * z2)  # var 1/2, cov(n1, n2) = 1/2: stationary
        else:
            self._n1 = self._n2 = 0.0

    def step(self, dt: float) -> None:
        if self.amplitude <= 0:
            return
        a = math.exp(-dt / self.tau)
        self._n1 = a * self._n1 + math.sqrt(1.0 - a * a) * float(self._rng.standard_normal())
        self._n2 = self._n2 + (1.0 - a) * (self._n1 - self._n2)

    @property
    def direction(self) -> float:
        """Current direction the air moves to (rad)."""
        return self.mean_direction + self.amplitude * math.sqrt(2.0) * self._n2

    @property
    def vector(self) -> np.ndarray:
        """Current uniform air velocity [wx, wy] (m/s)."""
        th = self.direction
        return np.array([self.speed * math.cos(th), self.speed * math.sin(th)])

    def at(self, xy: np.ndarray) -> np.ndarray:
        """(K, 2) air velocity at each point (uniform over the arena)."""
        xy = np.atleast_2d(xy)
        return np.broadcast_to(self.vector, (len(xy), 2)).copy()
