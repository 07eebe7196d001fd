"""Wheel odometry from the OI encoder counts (packets 43/44), wrap-safe in both directions.

The counts are 16-bit and roll over about every 14.5 m of wheel travel. The delta between two
readings is taken modulo 2^16 into -32768..32767, which works whether the counts are read signed
or unsigned and whether the wheel turns forwards or backwards (libcreate#70/#71 got reversing
wrong). Differential drive: d = (dl + dr)/2, dtheta = (dr - dl)/wheel_base, integrated at the
midpoint heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def wrap_delta(current: int, previous: int) -> int:
    """Signed difference of two 16-bit counter readings."""
    return ((int(current) - int(previous) + 32768) % 65536) - 32768


@dataclass(frozen=True)
class Geometry:
    wheel_base_m: float = 0.235
    ticks_per_rev: float = 508.8
    wheel_diameter_m: float = 0.072

    @property
    def m_per_tick(self) -> float:
        return math.pi * self.wheel_diameter_m / self.ticks_per_rev


#: Model geometry defaults (Create 2 / Roomba 600 from the OI spec; the 500 series shares the base).
GEOMETRY = {
    "create2": Geometry(0.235, 508.8, 0.072),
    "roomba500": Geometry(0.235, 508.8, 0.072),
}


class EncoderOdometry:
    def __init__(self, geometry: Geometry, pose=(0.0, 0.0, 0.0)):
        self.geometry = geometry
        self.pose = np.asarray(pose, dtype=float).copy()
        self._prev: tuple[int, int] | None = None
        self.distance_m = 0.0  # total |path| travelled, for diagnostics

    def reset(self, pose) -> None:
        self.pose = np.asarray(pose, dtype=float).copy()

    def update(self, left_counts: int, right_counts: int) -> tuple[float, float]:
        """Feed one encoder reading; returns (d, dtheta) since the previous one (0, 0 the first time)."""
        if self._prev is None:
            self._prev = (left_counts, right_counts)
            return 0.0, 0.0
        dl = wrap_delta(left_counts, self._prev[0]) * self.geometry.m_per_tick
        dr = wrap_delta(right_counts, self._prev[1]) * self.geometry.m_per_tick
        self._prev = (left_counts, right_counts)
        d = 0.5 * (dl + dr)
        dth = (dr - dl) / self.geometry.wheel_base_m
        x, y, th = self.pose
        mid = th + 0.5 * dth
        self.pose = np.array([x + d * math.cos(mid), y + d * math.sin(mid),
                              math.atan2(math.sin(th + dth), math.cos(th + dth))])
        self.distance_m += abs(d)
        return d, dth


def wheel_speeds(v: float, omega: float, wheel_base_m: float, v_max: float) -> tuple[float, float]:
    """(left, right) wheel speeds (m/s) for a body command, scaled down together so that neither
    exceeds v_max: the turn's curvature is kept when a command is clipped."""
    left = v - 0.5 * omega * wheel_base_m
    right = v + 0.5 * omega * wheel_base_m
    peak = max(abs(left), abs(right))
    if peak > v_max > 0:
        left, right = left * v_max / peak, right * v_max / peak
    return left, right


def body_speeds(left: float, right: float, wheel_base_m: float) -> tuple[float, float]:
    """(v, omega) from wheel speeds."""
    return 0.5 * (left + right), (right - left) / wheel_base_m
