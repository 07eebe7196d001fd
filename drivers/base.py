"""The one Driver interface every body implements (hardware, lockstep sim, emulated devices).

The driver owns time: `observe()` blocks until the next observation is due (a control period on
hardware, the next tick in lockstep) and returns it. The agent then computes a command and calls
`act()`. `stop()` must stop the wheels at once, never raise, and be safe to call at any time and
from any thread: it is the first thing the agent does on any fault.

Units are SI and frames follow REP 103: x forward, y left, z up, angles counter-clockwise.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np


class DriverFault(Exception):
    """A fault in the body (serial error, bump, cliff, stale sensor...). The agent stops the wheels.

    `cause` is a short machine-readable name used in events and drop counters.
    """

    def __init__(self, cause: str, detail: str = ""):
        self.cause = cause
        self.detail = detail
        super().__init__(f"{cause}: {detail}" if detail else cause)


@dataclass
class Observation:
    """What a robot knows about itself and its surroundings at one instant."""

    t: float  # driver clock, s (sim time in lockstep, monotonic time on hardware)
    pose: np.ndarray  # [x, y, theta] in the world/odometry frame (m, m, rad)
    velocity: np.ndarray  # [v, omega] measured (m/s, rad/s)
    wind: np.ndarray  # [wx, wy] air velocity in the world frame (m/s), the direction air moves to
    gas: float  # gas reading: concentration proxy (sensor units; the sim uses g/m^3)
    detection: bool  # the gas sensor's own thresholded detection (with hysteresis on hardware)
    ranges: np.ndarray  # (M,) range readings (m); np.inf where nothing returned
    range_angles: np.ndarray  # (M,) beam angles in the robot frame (rad)
    faults: tuple[str, ...] = ()  # active hazards, e.g. ("bump",), ("cliff",); empty when healthy
    tick: int | None = None  # lockstep tick index; None on hardware
    swarm_size: int | None = None  # lockstep only: robots alive in the world (for the sync barrier)
    extra: dict = field(default_factory=dict)  # driver-specific diagnostics (battery, mode...)


@dataclass(frozen=True)
class Command:
    """A velocity command in the robot frame."""

    v: float  # forward speed, m/s
    omega: float  # turn rate, rad/s (counter-clockwise positive)


STOP = Command(0.0, 0.0)


class Driver(abc.ABC):
    """A robot body. Subclasses live in their own modules and are chosen by name (drivers.registry)."""

    #: True for drivers whose clock is discrete and shared (lockstep sim): the agent then waits,
    #: each tick, for the states its peers publish for that same tick, which makes runs
    #: deterministic. Hardware drivers leave it False and the agent uses the newest peer states.
    lockstep: bool = False

    def open(self) -> None:
        """Connect to the body. Called once before the first observe()."""

    @abc.abstractmethod
    def observe(self, timeout: float) -> Observation:
        """Block until the next observation is due and return it.

        Raises TimeoutError if none arrives within `timeout` seconds, DriverFault on a body fault.
        """

    @abc.abstractmethod
    def act(self, cmd: Command) -> None:
        """Apply a velocity command (the driver enforces its own speed limits)."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop the wheels now. Idempotent, thread-safe, never raises."""

    def close(self) -> None:
        """Stop and release the body. Idempotent."""
        self.stop()
