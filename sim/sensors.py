"""Simulated sensors: gas (first-order response, noise, hysteresis), laser (URG-04LX geometry),
anemometer and pose.

The sensors draw no random numbers themselves: the world hands them standard-normal draws taken
from each robot's own stream, so a robot's readings never depend on how many other robots exist.
"""

from __future__ import annotations

import math

import numpy as np

from sim.arena import Arena, cast_discs


class GasSensors:
    """First-order gas sensors, one per robot (arrays indexed like the world's sorted robot ids).

    The sensing element follows dy/dt = (c - y) / tau, stepped exactly for a reading c held over
    dt: y <- y + (1 - exp(-dt/tau)) (c - y). The reported value is y plus Gaussian noise.
    Detection rises when the reported value exceeds `threshold` and clears when it falls below
    `release_level` (< threshold): a hysteresis band, so noise near the threshold does not chatter.
    """

    def __init__(self, tau_s: float, noise_std: float, threshold: float, release_level: float):
        self.tau = float(tau_s)
        self.noise_std = float(noise_std)
        self.on = float(threshold)
        self.off = float(release_level)
        self.level = np.zeros(0)  # filtered element response (g/m^3)
        self.reading = np.zeros(0)  # reported value (level + noise)
        self.detected = np.zeros(0, dtype=bool)

    def insert(self, i: int) -> None:
        """A new sensor at index i, in clean air."""
        self.level = np.insert(self.level, i, 0.0)
        self.reading = np.insert(self.reading, i, 0.0)
        self.detected = np.insert(self.detected, i, False)

    def remove(self, i: int) -> None:
        self.level = np.delete(self.level, i)
        self.reading = np.delete(self.reading, i)
        self.detected = np.delete(self.detected, i)

    def update(self, c: np.ndarray, dt: float, normals: np.ndarray) -> None:
        """Advance every element by dt under the instantaneous concentrations c (N,)."""
        alpha = 1.0 if self.tau == 0 else 1.0 - math.exp(-dt / self.tau)
        self.level = self.level + alpha * (np.asarray(c, float) - self.level)
        self.reading = self.level + self.noise_std * np.asarray(normals, float)
        self.detected = np.where(self.detected, self.reading >= self.off, self.reading > self.on)


class Laser:
    """A planar scanner at the robot centre: `beams` rays over `fov_rad` centred on the heading.

    The URG-04LX defaults (683 beams, 240 degrees, 0.02-5.6 m) come from sim.config. Readings
    below range_min or beyond range_max are "no return" (np.inf), as the URG-04LX reports them as
    errors. Rays hit walls, obstacle polygons, occupied map cells and the discs of other robots.
    """

    def __init__(self, beams: int, fov_rad: float, range_min_m: float, range_max_m: float,
                 noise_std_m: float = 0.0):
        self.angles = np.linspace(-fov_rad / 2, fov_rad / 2, beams) if beams > 1 else np.zeros(1)
        self.range_min = float(range_min_m)
        self.range_max = float(range_max_m)
        self.noise_std = float(noise_std_m)

    @classmethod
    def from_config(cls, cfg) -> "Laser":
        return cls(cfg.beams, cfg.fov_rad, cfg.range_min_m, cfg.range_max_m, cfg.noise_std_m)

    def scan(self, arena: Arena, poses: np.ndarray, radius: float, i: int,
             normals: np.ndarray | None = None) -> np.ndarray:
        """(M,) ranges for robot i among all robots `poses` (N, 3); normals (M,) for the noise."""
        x, y, th = poses[i]
        origin = np.array([x, y])
        world_angles = th + self.angles
        r = arena.cast(origin, world_angles, self.range_max)
        others = np.delete(poses[:, :2], i, axis=0)
        if len(others):
            near = ((others - origin) ** 2).sum(1) <= (self.range_max + radius) ** 2
            if near.any():
                r = np.minimum(r, cast_discs(origin, world_angles, others[near], radius))
        if self.noise_std > 0 and normals is not None:
            r = r + self.noise_std * normals
        return np.where((r >= self.range_min) & (r <= self.range_max), r, np.inf)


class Anemometer:
    """Wind vector at the robot (world frame) plus independent Gaussian noise per component."""

    def __init__(self, noise_std_mps: float):
        self.noise_std = float(noise_std_mps)

    def read(self, wind: np.ndarray, normals: np.ndarray) -> np.ndarray:
        return np.asarray(wind, float) + self.noise_std * np.asarray(normals, float)


class PoseSensor:
    """True pose plus optional Gaussian noise (position m, heading rad)."""

    def __init__(self, noise_std_m: float, noise_std_rad: float):
        self.std = np.array([noise_std_m, noise_std_m, noise_std_rad], dtype=float)

    def read(self, poses: np.ndarray, normals: np.ndarray) -> np.ndarray:
        noisy = np.asarray(poses, float) + self.std * np.asarray(normals, float)
        noisy[..., 2] = (noisy[..., 2] + np.pi) % (2 * np.pi) - np.pi
        return noisy
