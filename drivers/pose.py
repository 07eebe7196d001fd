"""Pose in the world frame: wheel odometry, optionally corrected by an external pose stream.

The odometry frame starts at the configured initial pose. A correction on
swarm/<swarm>/robots/<robot>/pose_fix (msgpack {"v":1,"t":float,"pose":[x,y,theta]}, e.g. from
AMCL or motion capture, as the paper's robots used AMCL) resets the transform world <- odometry so
that the current odometry pose maps onto the fix; later odometry moves are applied on top. Bad
messages are counted and dropped.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from swarmd import keys, messages
from swarmd.errors import ConfigError


def compose(a, b) -> np.ndarray:
    """SE(2) a ∘ b."""
    c, s = math.cos(a[2]), math.sin(a[2])
    th = a[2] + b[2]
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], math.atan2(math.sin(th), math.cos(th))])


def inverse(a) -> np.ndarray:
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2]])


class PoseEstimator:
    def __init__(self, initial=(0.0, 0.0, 0.0), session=None, swarm_id: str = "", robot_id: str = "",
                 use_fix: bool = False):
        self.world_from_odom = np.asarray(initial, dtype=float).copy()
        self.drops = messages.DropCounter()
        self.fixes = 0
        self.last_fix_t: float | None = None
        self._lock = threading.Lock()
        self._odom = np.zeros(3)  # newest odometry pose seen (odometry frame)
        self._sub = None
        if use_fix:
            if session is None:
                raise ConfigError("driver.pose.source", "zenoh", "needs a Zenoh session (none was given)")
            self._session = session
            self.key = keys.pose_fix(swarm_id, robot_id)

    def open(self) -> None:
        if hasattr(self, "key"):
            self._sub = self._session.declare_subscriber(self.key, self._on_sample)

    def _on_sample(self, sample) -> None:
        msg = messages.receive_sample("pose_fix", sample, self.drops)
        if msg is not None:
            self.apply_fix(msg["pose"])

    def apply_fix(self, pose) -> None:
        p = np.asarray(pose, dtype=float)
        with self._lock:
            self.world_from_odom = compose(p, inverse(self._odom))
            self.fixes += 1
            self.last_fix_t = time.monotonic()

    def world_pose(self, odom_pose) -> np.ndarray:
        with self._lock:
            self._odom = np.asarray(odom_pose, dtype=float).copy()
            return compose(self.world_from_odom, self._odom)

    def close(self) -> None:
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:
                pass
            self._sub = None
