"""The one Driver interface every body implements (hardware, lockstep sim, emulated devices),
the types that cross it (Observation, Command, DriverFault), and the table of driver kinds.

The driver owns time: `observe()` blocks until the next observation is due (a control period on
hardware, the next tick in lockstep) and returns it. The agent then computes a command and calls
`act()`. `stop()` must stop the wheels at once, never raise, and be safe to call at any time and
from any thread: it is the first thing the agent does on any fault.

Units are SI and frames follow REP 103: x forward, y left, z up, angles counter-clockwise.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from swarmd.errors import ConfigError, DriverFault

__all__ = ["STOP", "Command", "Driver", "DriverFault", "DriverKind", "Observation", "driver_kind",
           "kinds", "make_driver", "register_kind", "validate_driver_table"]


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

    def health(self) -> dict:
        """How the body is doing, for the agent's status (drivers/hardware.py documents its keys)."""
        return {}


# ---------------------------------------------------------------------------- the kinds table
# python-can style: the core keeps a table of driver kinds by name; the `drivers` package adds
# its kinds to it when imported (drivers/registry.py). The core never imports a driver itself,
# so layers point one way: whoever builds an agent (the swarmd daemon, the sim launcher) imports
# `drivers` first.


@dataclass(frozen=True)
class DriverKind:
    """One entry of the table: how to check a [driver] table and how to build the driver."""

    name: str
    #: validate(table) -> None; raises ConfigError naming the dotted field (driver.<...>)
    validate: Callable[[dict], Any]
    #: build(table, session, swarm_id, robot_id, drops) -> Driver (not opened)
    build: Callable[..., Driver]
    #: the files the table names (for `swarmd --check`): table -> [(field, path), ...]
    files: Callable[[dict], list[tuple[str, str]]] = lambda table: []


_KINDS: dict[str, DriverKind] = {}


def register_kind(kind: DriverKind) -> None:
    """Add (or replace) a driver kind in the table."""
    _KINDS[kind.name] = kind


def kinds() -> tuple[str, ...]:
    """The registered kind names, sorted."""
    return tuple(sorted(_KINDS))


def driver_kind(table: Any) -> DriverKind:
    """The table's kind entry; a ConfigError naming driver.kind when it is unknown."""
    if not isinstance(table, dict):
        raise ConfigError("driver", table, "must be a table with a 'kind'")
    name = table.get("kind")
    if not _KINDS:
        raise ConfigError("driver.kind", name, "no driver kinds are registered (import the drivers package first)")
    if name not in _KINDS:
        raise ConfigError("driver.kind", name, f"must be one of {', '.join(kinds())}")
    return _KINDS[name]


def validate_driver_table(table: Any) -> None:
    """Check a [driver] table against its kind; raises ConfigError naming the field."""
    driver_kind(table).validate(table)


def make_driver(table: dict, session, swarm_id: str, robot_id: str, drops=None) -> Driver:
    """Build (not open) the driver a validated [driver] table names."""
    kind = driver_kind(table)
    kind.validate(table)
    return kind.build(table, session, swarm_id, robot_id, drops)
