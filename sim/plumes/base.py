"""The one interface every plume model implements.

Time flows through `step(t, dt, wind)`: t is the time at the end of the step, wind the uniform air
velocity [wx, wy] (m/s) in force during it. `concentration` is the model's concentration field at
the current time (g/m^3); `sample` is what one instantaneous sensor reading sees there (for the
Gaussian model: an odour patch or clean air; for the others the field itself).
"""

from __future__ import annotations

import abc

import numpy as np


class Plume(abc.ABC):
    #: world (x, y) of the odour source (m)
    source_xy: np.ndarray

    @abc.abstractmethod
    def reset(self, rng: np.random.Generator) -> None:
        """Back to t = 0 with a new random stream."""

    @abc.abstractmethod
    def step(self, t: float, dt: float, wind: np.ndarray) -> None:
        """Advance the plume by dt, ending at time t, under the uniform wind [wx, wy]."""

    @abc.abstractmethod
    def concentration(self, xy: np.ndarray) -> np.ndarray:
        """(K,) concentration (g/m^3) at points xy (K, 2) at the current time."""

    def sample(self, xy: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        """(K,) one instantaneous reading per point, given one U(0, 1) draw per point (drawn by
        the caller from each robot's own stream). Default: the concentration itself."""
        return self.concentration(xy)

    def grid(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """(ny, nx) concentration on the grid of xs (nx,), ys (ny,), for pictures."""
        gx, gy = np.meshgrid(np.asarray(xs, float), np.asarray(ys, float))
        pts = np.column_stack([gx.ravel(), gy.ravel()])
        return self.concentration(pts).reshape(gy.shape)

    def wind_at(self, xy: np.ndarray) -> np.ndarray | None:
        """(K, 2) wind from the model's own data, or None if the model carries none."""
        return None
