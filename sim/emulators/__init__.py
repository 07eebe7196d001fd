"""Device emulators: the sim world behind a Roomba (OI), a URG-04LX (SCIP 2.0) and a gas ADC
bridge, each on its own pseudo-terminal, so the real hardware drivers run against the sim.

`EmulatedRobot(world, robot_id)` serves one robot; the sim server calls `sync()` after every
`world.step()` and feeds `command()` (the wheel speeds the driver last sent) into the next step.
`driver_config(em)` is the [driver] table pointing a HardwareDriver at its ports.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile

import numpy as np

from swarmd.driver import Command
from drivers.roomba.odometry import Geometry
from sim.emulators.gas import EmulatedChannel, GasBridgeEmulator
from sim.emulators.roomba import RoombaEmulator
from sim.emulators.urg import UrgEmulator

#: The paper's robots carried a Figaro TGS2620 and an e2v MiCS-5521.
DEFAULT_GAS_CHANNELS = (
    EmulatedChannel("tgs2620", "tgs2620", r_load_ohm=10e3, v_supply=5.0, r_air_ohm=20e3),
    EmulatedChannel("mics5521", "mics5521", r_load_ohm=100e3, v_supply=5.0, r_air_ohm=300e3),
)


def _world_threshold(world) -> float | None:
    cfg = getattr(world, "cfg", None)
    fn = getattr(cfg, "gas_threshold", None)
    return float(fn()) if callable(fn) else None


class EmulatedRobot:
    def __init__(self, world, robot_id: str, link_dir: str | None = None, roomba_baud: int = 115200,
                 geometry: Geometry = Geometry(), gas_channels=DEFAULT_GAS_CHANNELS, laser: bool = True):
        self.world = world
        self.robot_id = robot_id
        self.geometry = geometry
        self._own_dir = link_dir is None
        self.link_dir = link_dir or tempfile.mkdtemp(prefix=f"swarmd-emu-{robot_id}-")
        self.roomba = RoombaEmulator(self.link_dir, roomba_baud, geometry)
        self.urg = UrgEmulator(self.link_dir) if laser else None
        # Scale each sensor curve to the world's detection threshold: at that concentration
        # Rs/R0 = 2^-b (0.70 for a TGS2620), past the drivers' default 25 % drop.
        threshold = _world_threshold(world)
        if threshold is not None:
            gas_channels = [dataclasses.replace(ch, c_scale=threshold) for ch in gas_channels]
        self.gas = GasBridgeEmulator(gas_channels, link_dir=self.link_dir)
        self.gas_channels = tuple(gas_channels)
        self._last_pose = np.asarray(world.poses()[robot_id], dtype=float).copy()
        self.initial_pose = self._last_pose.copy()
        self.bumps = 0
        self.sync()

    @property
    def ports(self) -> dict[str, str]:
        out = {"roomba": self.roomba.path, "gas": self.gas.path}
        if self.urg is not None:
            out["urg"] = self.urg.path
        return out

    def command(self) -> Command:
        v, omega = self.roomba.body_command()
        return Command(float(v), float(omega))

    def sync(self) -> None:
        """After a world step: wheel travel into the encoders, bump from a blocked move, the new
        scan and the gas reading at the robot."""
        pose = np.asarray(self.world.poses()[self.robot_id], dtype=float)
        prev = self._last_pose
        dth = math.atan2(math.sin(pose[2] - prev[2]), math.cos(pose[2] - prev[2]))
        mid = prev[2] + 0.5 * dth
        d = (pose[0] - prev[0]) * math.cos(mid) + (pose[1] - prev[1]) * math.sin(mid)
        half = 0.5 * self.geometry.wheel_base_m
        self.roomba.advance(d - dth * half, d + dth * half)
        self._last_pose = pose.copy()
        obs = self.world.observe(self.robot_id)
        blocked = bool(obs.extra.get("blocked", False)) or "bump" in obs.faults
        if blocked and not self.roomba.hazards["bump_left"]:
            self.bumps += 1
        self.roomba.set_hazards(bump_left=blocked, bump_right=blocked)
        if self.urg is not None:
            self.urg.set_scan(obs.ranges, obs.range_angles)
        self.gas.set_concentration(obs.gas)

    def close(self) -> None:
        for dev in (self.roomba, self.urg, self.gas):
            if dev is not None:
                dev.close()
        if self._own_dir:
            try:
                os.rmdir(self.link_dir)
            except OSError:
                pass


def driver_config(em: EmulatedRobot, rate_hz: float = 10.0) -> dict:
    """The [driver] table for a HardwareDriver on this emulated robot."""
    cfg = {
        "kind": "hardware",
        "rate_hz": rate_hz,
        "stale_after_s": 0.5,
        "roomba": {"port": em.roomba.path, "model": "create2", "mode": "safe", "v_max_mps": 0.3,
                   "wheel_base_m": em.geometry.wheel_base_m, "ticks_per_rev": em.geometry.ticks_per_rev,
                   "wheel_diameter_m": em.geometry.wheel_diameter_m},
        "gas": {"port": em.gas.path, "channels": [
            {"name": ch.name, "model": ch.model, "r_load_ohm": ch.r_load_ohm, "v_supply": ch.v_supply,
             "r0_ohm": ch.r_air_ohm} for ch in em.gas_channels]},
        "wind": {"source": "zenoh"},
        "pose": {"source": "odometry", "initial": [float(x) for x in em.initial_pose]},
    }
    if em.urg is not None:
        cfg["urg"] = {"port": em.urg.path}
    return cfg


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items() if x is not None) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def toml_text(data: dict, _prefix: str = "") -> str:
    """A nested dict as TOML: sub-dicts become [a.b] tables, lists of dicts inline tables,
    None values are left out. Enough for agent configs carrying a hardware [driver] table."""
    scalars = [f"{k} = {_toml_value(v)}" for k, v in data.items() if v is not None and not isinstance(v, dict)]
    out = "\n".join(scalars) + ("\n" if scalars else "")
    for k, v in data.items():
        if isinstance(v, dict):
            name = f"{_prefix}{k}"
            out += f"\n[{name}]\n" + toml_text(v, name + ".")
    return out


__all__ = ["EmulatedRobot", "driver_config", "toml_text", "DEFAULT_GAS_CHANNELS"]
