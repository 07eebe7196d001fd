"""Simulated sensors for a batch of trials x robots: gas (first-order response, noise,
hysteresis), laser (URG-04LX geometry), anemometer and pose.

The sensors draw no random numbers themselves: the world hands them standard-normal draws from
its counter-based noise (sim/noise.py), one stream per sensor, so a robot's readings never depend
on how many other robots exist. Arrays are (B, N) or (B, N, k): B trials of N robots.
"""

from __future__ import annotations

import math

import numpy as np

from sim.raycast import cast_discs, cast_segments


class GasSensors:
    """First-order gas sensors, one per robot, arrays (B, N) indexed like the world's robots.

    The sensing element follows dy/dt = (c - y) / tau, stepped exactly for a reading c held over
    dt: y <- y + (1 - exp(-dt/tau)) (c - y). The reported value is y plus Gaussian noise.
    Detection rises when the reported value exceeds `threshold` and clears when it falls below
    `release_level` (< threshold): a hysteresis band, so noise near the threshold does not chatter.
    """

    def __init__(self, tau_s: float, noise_std: float, threshold: float, release_level: float, trials: int = 1):
        self.tau = float(tau_s)
        self.noise_std = float(noise_std)
        self.on = float(threshold)
        self.off = float(release_level)
        self.level = np.zeros((trials, 0))  # filtered element response (g/m^3)
        self.reading = np.zeros((trials, 0))  # reported value (level + noise)
        self.detected = np.zeros((trials, 0), dtype=bool)

    def insert(self, i: int) -> None:
        """A new sensor at robot index i, in clean air (every trial)."""
        self.level = np.insert(self.level, i, 0.0, axis=1)
        self.reading = np.insert(self.reading, i, 0.0, axis=1)
        self.detected = np.insert(self.detected, i, False, axis=1)

    def remove(self, i: int) -> None:
        self.level = np.delete(self.level, i, axis=1)
        self.reading = np.delete(self.reading, i, axis=1)
        self.detected = np.delete(self.detected, i, axis=1)

    def select(self, trials) -> None:
        """Keep only the given trials (an index or boolean mask over the leading axis)."""
        self.level, self.reading, self.detected = self.level[trials], self.reading[trials], self.detected[trials]

    def update(self, c: np.ndarray, dt: float, normals: np.ndarray | None) -> None:
        """Advance every element by dt under the instantaneous concentrations c (B, N)."""
        alpha = 1.0 if self.tau == 0 else 1.0 - math.exp(-dt / self.tau)
        self.level = self.level + alpha * (np.asarray(c, float) - self.level)
        self.reading = self.level if normals is None else self.level + self.noise_std * normals
        self.detected = np.where(self.detected, self.reading >= self.off, self.reading > self.on)


def beam_angles(beams: int, fov_rad: float) -> tuple[np.ndarray, float, float]:
    """(angles (M,), angle_min, angle_step): `beams` rays over `fov_rad` centred on the heading,
    beam i at angle_min + i * angle_step (the form the lockstep wire carries them in)."""
    if beams <= 1:
        return np.zeros(1), 0.0, 0.0
    angle_min = -fov_rad / 2
    step = fov_rad / (beams - 1)
    return angle_min + step * np.arange(beams), angle_min, step


class Laser:
    """A planar scanner at the robot centre: `beams` rays over `fov_rad` centred on the heading.

    The URG-04LX defaults (683 beams, 240 degrees, 0.02-5.6 m) come from sim.config. Readings
    below range_min or beyond range_max are "no return" (np.inf), as the URG-04LX reports them as
    errors. Rays hit walls, obstacle polygons, occupied map cells and the discs of other robots of
    the same trial. Ranges are reported at float32 precision (what the lockstep wire carries).
    """

    def __init__(self, beams: int, fov_rad: float, range_min_m: float, range_max_m: float,
                 noise_std_m: float = 0.0):
        self.angles, self.angle_min, self.angle_step = beam_angles(beams, fov_rad)
        self.range_min = float(range_min_m)
        self.range_max = float(range_max_m)
        self.noise_std = float(noise_std_m)

    @classmethod
    def from_config(cls, cfg) -> "Laser":
        return cls(cfg.beams, cfg.fov_rad, cfg.range_min_m, cfg.range_max_m, cfg.noise_std_m)

    def scan_all(self, arena, poses: np.ndarray, radius: float, reach: float | None = None,
                 normals: np.ndarray | None = None, pairs=None) -> np.ndarray:
        """(B, N, M) ranges of every robot of every trial; poses (B, N, 3).

        `reach` (<= range_max) stops the rays early: beyond it every beam reads "no return". The
        batch engine uses it when the brain ignores anything farther (docs/world.md). `pairs`
        (a sim.spatial.PairCache) finds the robots each one can see."""
        from sim.spatial import close_pairs, directed

        b, n = poses.shape[:2]
        m = len(self.angles)
        reach = self.range_max if reach is None else min(float(reach), self.range_max)
        flat = poses.reshape(-1, 3)
        origins, headings = flat[:, :2], flat[:, 2]
        out = np.full((b * n, m), np.inf)
        cast_segments(arena.segments, origins, headings, self.angles, reach, out)
        groups = np.repeat(np.arange(b), n)
        if pairs is not None:
            owner, target = pairs.edges(origins, groups, reach + radius)
        else:
            owner, target = directed(*close_pairs(origins, groups, reach + radius), b * n)
        cast_discs(origins, headings, self.angles, origins, owner, target, radius, reach, out)
        if self.noise_std > 0 and normals is not None:
            out = out + self.noise_std * normals.reshape(b * n, m)
        out = np.where((out >= self.range_min) & (out <= self.range_max), out, np.inf)
        return out.astype(np.float32).astype(np.float64).reshape(b, n, m)


def anemometer(wind: np.ndarray, noise_std_mps: float, normals: np.ndarray | None) -> np.ndarray:
    """Wind vector at the robot (world frame) plus independent Gaussian noise per component."""
    if noise_std_mps <= 0 or normals is None:
        return np.asarray(wind, float).copy()
    return np.asarray(wind, float) + noise_std_mps * np.asarray(normals, float)


def pose_reading(poses: np.ndarray, std_m: float, std_rad: float, normals: np.ndarray | None) -> np.ndarray:
    """True pose plus optional Gaussian noise (position m, heading rad), heading wrapped."""
    if (std_m <= 0 and std_rad <= 0) or normals is None:
        return np.asarray(poses, float).copy()
    noisy = np.asarray(poses, float) + np.array([std_m, std_m, std_rad]) * np.asarray(normals, float)
    noisy[..., 2] = (noisy[..., 2] + np.pi) % (2 * np.pi) - np.pi
    return noisy
