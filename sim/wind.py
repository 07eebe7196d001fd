"""Wind: a uniform air velocity with an optional slow meander of its direction, one per trial.

The meander is a smooth coloured-noise process: an Ornstein-Uhlenbeck process n1 (unit variance,
correlation time tau) passed through a first-order low-pass filter of the same time constant,
    n1 <- a n1 + sqrt(1 - a^2) xi,    n2 <- n2 + (1 - a)(n1 - n2),    a = exp(-dt / tau).
The filter makes the direction change smoothly from tick to tick (the OU process alone is rough).
In continuous time n2 has variance 1/2, so the direction is
    theta(t) = direction_rad + meander_amplitude_rad * sqrt(2) * n2(t)
and meander_amplitude_rad is (to within discretisation) the standard deviation of the direction.
The process starts in its stationary distribution, so t = 0 is not special. Direction is where
the air moves TO (world frame, CCW from +x).

State is one (n1, n2) per trial; the draws xi come from the counter-based noise (sim/noise.py),
keyed by each trial's seed and the tick, so B trials step in one numpy pass.
"""

from __future__ import annotations

import math

import numpy as np

from sim import noise

_MEANDER_INIT = 0xFFFFFFFF  # the "tick" of the stationary start draws


class Wind:
    def __init__(self, speed_mps: float, direction_rad: float, meander_amplitude_rad: float = 0.0,
                 meander_tau_s: float = 20.0):
        self.speed = float(speed_mps)
        self.mean_direction = float(direction_rad)
        self.amplitude = float(meander_amplitude_rad)
        self.tau = float(meander_tau_s)
        self._keys = np.array([noise.trial_key(0)], dtype=np.uint64)
        self._n1 = np.zeros(1)
        self._n2 = np.zeros(1)

    @classmethod
    def from_config(cls, cfg) -> "Wind":
        return cls(cfg.speed_mps, cfg.direction_rad, cfg.meander_amplitude_rad, cfg.meander_tau_s)

    def reset(self, trial_keys) -> None:
        """Start every trial's meander in its stationary distribution."""
        self._keys = np.asarray(trial_keys, dtype=np.uint64).reshape(-1)
        b = len(self._keys)
        if self.amplitude > 0:
            z = noise.normals(self._keys, np.zeros(1, dtype=np.uint64), _MEANDER_INIT, noise.WIND_MEANDER, 2)[:, 0]
            self._n1 = z[:, 0].copy()
            self._n2 = 0.5 * z[:, 0] + 0.5 * z[:, 1]  # var 1/2, cov(n1, n2) = 1/2: stationary
        else:
            self._n1 = np.zeros(b)
            self._n2 = np.zeros(b)

    def select(self, trials) -> None:
        self._keys, self._n1, self._n2 = self._keys[trials], self._n1[trials], self._n2[trials]

    def step(self, dt: float, tick: int) -> None:
        """Advance every trial's meander by dt; `tick` is the tick being entered."""
        if self.amplitude <= 0:
            return
        a = math.exp(-dt / self.tau)
        xi = noise.normals(self._keys, np.zeros(1, dtype=np.uint64), tick, noise.WIND_MEANDER, 1)[:, 0, 0]
        self._n1 = a * self._n1 + math.sqrt(1.0 - a * a) * xi
        self._n2 = self._n2 + (1.0 - a) * (self._n1 - self._n2)

    @property
    def directions(self) -> np.ndarray:
        """(B,) current direction the air moves to (rad), per trial."""
        return self.mean_direction + self.amplitude * math.sqrt(2.0) * self._n2

    @property
    def vectors(self) -> np.ndarray:
        """(B, 2) current uniform air velocity [wx, wy] (m/s), per trial."""
        th = self.directions
        return np.stack([self.speed * np.cos(th), self.speed * np.sin(th)], axis=-1)

    @property
    def direction(self) -> float:
        """The first trial's direction (rad)."""
        return float(self.directions[0])

    @property
    def vector(self) -> np.ndarray:
        """The first trial's air velocity [wx, wy] (m/s)."""
        return self.vectors[0].copy()

    def at(self, xy: np.ndarray) -> np.ndarray:
        """(K, 2) air velocity at each point of the first trial (uniform over the arena)."""
        xy = np.atleast_2d(xy)
        return np.broadcast_to(self.vector, (len(xy), 2)).copy()
