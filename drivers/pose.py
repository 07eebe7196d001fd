"""Pose in the world frame: wheel odometry anchored by an initial pose or by pose fixes.

The world-from-odometry transform starts at the configured `initial` pose. Without one the robot
does not know where it is: `faults()` reports "no_pose_fix" (the driver refuses to move, the
agent publishes no state) until the first fix. A fix (`apply_fix`, called by the agent for each
valid message on swarm/<swarm>/robots/<robot>/pose_fix: `swarm pose`, the supervisor placing the
robots for a trial, or a localisation stream such as AMCL or motion capture) resets the transform
so that the current odometry pose maps onto the fix: odometry restarts from there.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from swarmd.errors import ConfigError
from swarmd.messages import FAULT_NO_POSE_FIX


def compose(a, b) -> np.ndarray:
    """SE(2) a ∘ b."""
    c, s = math.cos(a[2]), math.sin(a[2])
    th = a[2] + b[2]
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], math.atan2(math.sin(th), math.cos(th))])


def inverse(a) -> np.ndarray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2]])


class PoseEstimator:
    """`initial`: (x, y, theta) or None (wait for a fix). `source` names the config's pose source
    ("odometry" or "zenoh": both take fixes; the name is what status reports)."""

    def __init__(self, initial=None, source: str = "odometry"):
        self.source = source
        self.world_from_odom = None if initial is None else self._checked(initial, "driver.pose.initial")
        self.fixes = 0
        self.last_fix_t: float | None = None
        self._lock = threading.Lock()
        self._odom = np.zeros(3)  # newest odometry pose seen (odometry frame)

    @staticmethod
    def _checked(pose, field: str) -> np.ndarray:
        try:
            p = np.asarray(pose, dtype=float).reshape(3)
        except (TypeError, ValueError):
            raise ConfigError(field, pose, "must be three numbers (x, y, theta)") from None
        if not np.all(np.isfinite(p)):
            raise ConfigError(field, list(p), "must be finite")
        return p

    def open(self) -> None:
        pass

    def apply_fix(self, pose) -> None:
        """The robot is at `pose` (world frame) now; ConfigError if it is not three finite numbers."""
        p = self._checked(pose, "pose_fix.pose")
        with self._lock:
            self.world_from_odom = compose(p, inverse(self._odom))
            self.fixes += 1
            self.last_fix_t = time.monotonic()

    def world_pose(self, odom_pose) -> np.ndarray:
        """The world pose for an odometry pose (the odometry itself while no pose is known)."""
        with self._lock:
            self._odom = np.asarray(odom_pose, dtype=float).copy()
            if self.world_from_odom is None:
                return self._odom.copy()
            return compose(self.world_from_odom, self._odom)

    def faults(self, now=None) -> tuple[str, ...]:
        return (FAULT_NO_POSE_FIX,) if self.world_from_odom is None else ()

    @property
    def label(self) -> str:
        """'<source>:initial', '<source>:fix' or '<source>:none' (no pose yet), for status."""
        if self.world_from_odom is None:
            return f"{self.source}:none"
        return f"{self.source}:{'fix' if self.fixes else 'initial'}"

    def close(self) -> None:
        pass
