"""HardwareDriver: a real robot composed from config (Roomba base, URG ranger, gas bridge, wind
source, pose), behind the one Driver interface. The [driver] table is documented in docs/hardware.md.

Reader threads (drivers/device.py) keep the newest data of each device; observe() returns it at
`rate_hz`. Any fault (bump, cliff, wheel_drop, mode_lost, missing:<device>, serial:<device>,
stale:<device>) is listed in Observation.faults and the wheels are stopped before observe()
returns (the base's own reader thread has already stopped them for its hazards).

open() never fails because a device is absent or does not answer: that device is reported
`missing:<device>` in every observation (the wheels stay stopped) and its reader thread keeps
trying until it appears, when the fault clears. health() says how each device is doing.
"""

from __future__ import annotations

import threading
import time
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from swarmd.driver import STOP, Command, Driver, DriverFault, Observation
from drivers.gas import calibration
from drivers.device import SerialDevice
from drivers.gas.bridge import Channel, GasBridge
from drivers.pose import PoseEstimator
from drivers.roomba.base import RoombaBase
from drivers.roomba.odometry import GEOMETRY, Geometry
from drivers.urg.ranger import UrgRanger
from drivers.wind import FixedWind, SerialAnemometer, ZenohWind
from swarmd.errors import ConfigError, config_error


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class RoombaConfig(_M):
    port: str = Field(min_length=1)
    baud: Literal[115200, 57600, 38400, 19200, 9600] | None = None  # None: probe 115200, 57600, 19200
    model: Literal["create2", "roomba500"] = "create2"
    wheel_base_m: float | None = Field(None, gt=0.05, lt=1.0)  # None: the model's value
    ticks_per_rev: float | None = Field(None, gt=0)
    wheel_diameter_m: float | None = Field(None, gt=0.01, lt=0.5)
    v_max_mps: float = Field(0.3, gt=0, le=0.5)
    mode: Literal["safe", "full"] = "safe"
    mode_report_offset: Literal[0, 1] = 0  # 1 for Roomba 6xx units that report the mode one too high

    def geometry(self) -> Geometry:
        g = GEOMETRY[self.model]
        return Geometry(self.wheel_base_m or g.wheel_base_m, self.ticks_per_rev or g.ticks_per_rev,
                        self.wheel_diameter_m or g.wheel_diameter_m)


class UrgConfig(_M):
    port: str = Field(min_length=1)
    start_step: int | None = Field(None, ge=0, le=768)
    end_step: int | None = Field(None, ge=0, le=768)
    cluster: int = Field(1, ge=1, le=99)
    mount_yaw_rad: float = 0.0
    baud: int = 19200  # RS-232 units only; ignored over USB


class GasChannelConfig(_M):
    name: str = Field(min_length=1, max_length=32)
    model: Literal["tgs2620", "mics5521"] = "tgs2620"
    r_load_ohm: float = Field(10e3, gt=0)
    v_supply: float = Field(5.0, gt=0, le=5.5)
    wiring: Literal["load", "sensor"] = "load"
    r0_ohm: float | None = Field(None, gt=0)


class GasConfig(_M):
    port: str = Field(min_length=1)
    channels: list[GasChannelConfig] = Field(min_length=1, max_length=8)
    threshold: float = Field(0.25, gt=0, lt=1)  # detection when Rs/R0 < 1 - threshold
    confirm: int = Field(3, ge=1)
    baseline_tau_s: float = Field(300.0, gt=0)
    warmup_s: float = Field(0.0, ge=0)
    rate_hz: int = Field(10, ge=1, le=50)
    calibration: str | None = None
    baud: int = 115200


class WindConfig(_M):
    source: Literal["zenoh", "serial", "fixed"] = "zenoh"
    port: str | None = None
    baud: int = 4800
    speed_mps: float = Field(0.0, ge=0)
    direction_rad: float = 0.0
    stale_after_s: float = Field(3.0, gt=0)


class PoseConfig(_M):
    source: Literal["odometry", "zenoh"] = "odometry"  # both take pose fixes (drivers/pose.py)
    #: None: the robot waits for a pose fix (swarm pose, the supervisor) before it moves
    initial: tuple[float, float, float] | None = None


class HardwareConfig(_M):
    kind: Literal["hardware"] = "hardware"
    rate_hz: float = Field(10.0, gt=0, le=50)
    stale_after_s: float = Field(0.5, gt=0)
    roomba: RoombaConfig
    urg: UrgConfig | None = None
    gas: GasConfig | None = None
    wind: WindConfig = Field(default_factory=WindConfig)
    pose: PoseConfig = Field(default_factory=PoseConfig)


def validate_config(config: dict) -> HardwareConfig:
    """The [driver] table -> HardwareConfig; errors name the field, e.g. driver.roomba.port."""
    if isinstance(config, HardwareConfig):
        return config
    if not isinstance(config, dict):
        raise ConfigError("driver", config, "must be a table")
    try:
        cfg = HardwareConfig.model_validate(config)
    except ValidationError as exc:
        raise config_error(exc, config, origin="driver") from None
    if cfg.wind.source == "serial" and not cfg.wind.port:
        raise ConfigError("driver.wind.port", cfg.wind.port, "required when driver.wind.source is 'serial'")
    if cfg.urg and cfg.urg.start_step is not None and cfg.urg.end_step is not None \
            and cfg.urg.end_step < cfg.urg.start_step:
        raise ConfigError("driver.urg.end_step", cfg.urg.end_step, "must not be below driver.urg.start_step")
    return cfg


def gas_channels(channels, r0: dict[str, float] | None = None,
                 origin: str = "driver.gas.channels") -> list[Channel]:
    """Channel tables (or GasChannelConfig) -> Channels, each with its R0 from `r0_ohm`, else from
    `r0` (a calibration file's, by name), else None (learnt). Errors name `<origin>[i].<field>`."""
    r0 = r0 or {}
    out = []
    for i, ch in enumerate(channels):
        if not isinstance(ch, GasChannelConfig):
            try:
                ch = GasChannelConfig.model_validate(ch)
            except ValidationError as exc:
                raise config_error(exc, ch, origin=f"{origin}[{i}]") from None
        out.append(Channel(ch.name, ch.model, ch.r_load_ohm, ch.v_supply, ch.wiring, ch.r0_ohm or r0.get(ch.name)))
    return out


def calibration_r0(path: str | None, field: str = "driver.gas.calibration") -> dict[str, float]:
    """R0 per channel name from a calibration file ({} without one)."""
    return calibration.load(path, field) if path else {}


def named_files(config: dict) -> list[tuple[str, str]]:
    """The files (not devices) a [driver] table names, as (field, path), for `swarmd --check`."""
    cfg = validate_config(config)
    out = []
    if cfg.gas is not None and cfg.gas.calibration:
        out.append(("driver.gas.calibration", cfg.gas.calibration))
    return out


#: how long open() waits for the devices' first connection attempts (then they carry on alone)
OPEN_WAIT_S = 10.0


class HardwareDriver(Driver):
    lockstep = False
    config_model = HardwareConfig

    def __init__(self, config: dict, zenoh_session=None, swarm_id: str = "", robot_id: str = ""):
        self.cfg = validate_config(config)
        c = self.cfg
        self.session = zenoh_session
        self.swarm_id, self.robot_id = swarm_id, robot_id
        self.base = RoombaBase(c.roomba.port, c.roomba.baud, c.roomba.model, c.roomba.geometry(),
                               c.roomba.v_max_mps, c.roomba.mode, c.roomba.mode_report_offset,
                               c.stale_after_s)
        self.urg = (UrgRanger(c.urg.port, c.urg.start_step, c.urg.end_step, c.urg.cluster,
                              c.urg.mount_yaw_rad, c.stale_after_s, c.urg.baud) if c.urg else None)
        self.gas = self._make_gas(c.gas) if c.gas else None
        w = c.wind
        if w.source == "fixed":
            self.wind = FixedWind(w.speed_mps, w.direction_rad)
        elif w.source == "serial":
            self.wind = SerialAnemometer(w.port, w.baud, w.stale_after_s)
        else:
            self.wind = ZenohWind(zenoh_session, swarm_id, w.stale_after_s)
        self.pose = PoseEstimator(c.pose.initial, c.pose.source)
        self.period = 1.0 / c.rate_hz
        self._next = None
        self._opened: list = []
        self._last_wind = np.zeros(2)
        self._lock = threading.Lock()

    def _make_gas(self, g: GasConfig) -> GasBridge:
        return GasBridge(g.port, gas_channels(g.channels, calibration_r0(g.calibration)), g.threshold, g.confirm,
                         g.baseline_tau_s, g.warmup_s, g.rate_hz, g.baud, stale_after_s=self.cfg.stale_after_s)

    @property
    def devices(self) -> dict[str, SerialDevice]:
        """The serial devices of this robot by name (roomba, urg, gas, and a serial anemometer)."""
        out = {"roomba": self.base, "urg": self.urg, "gas": self.gas}
        if isinstance(self.wind, SerialDevice):
            out["wind"] = self.wind
        return {k: v for k, v in out.items() if v is not None}

    # ------------------------------------------------------------ Driver
    def open(self) -> None:
        """Start every device (each connects on its own thread, all at once) and the Zenoh parts,
        then wait for each device's first attempt. A device that is absent or does not answer
        does not make open() fail: it is reported missing and retried in the background."""
        try:
            for dev in self.devices.values():
                dev.open_retrying()
                self._opened.append(dev)
            for part in (self.wind, self.pose):
                if not isinstance(part, SerialDevice):
                    part.open()
                    self._opened.append(part)
        except BaseException:
            self.close()
            raise
        deadline = time.monotonic() + OPEN_WAIT_S
        for dev in self.devices.values():
            dev.wait_attempted(max(0.0, deadline - time.monotonic()))
        self._next = time.monotonic()

    def _faults(self, now: float, take: bool = False) -> tuple[str, ...]:
        out = list(self.base.take_faults(now) if take else self.base.faults(now))
        if self.urg is not None:
            out += self.urg.faults(now)
        if self.gas is not None:
            out += self.gas.faults(now)
        out += self.wind.faults(now)
        out += self.pose.faults(now)
        return tuple(dict.fromkeys(out))

    def health(self) -> dict:
        """How the body is doing, for the agent's status: each device's state ("ok", "stale",
        "missing", "reconnecting", "closed"), why a missing or reconnecting device is not there,
        the battery from the newest Roomba frame (None before the first), and the pose source."""
        now = time.monotonic()
        devices = {name: dev.status(now) for name, dev in self.devices.items()}
        if "wind" not in devices:
            devices["wind"] = self.wind.status(now)
        errors = {name: dev.last_error for name, dev in self.devices.items()
                  if devices[name] in ("missing", "reconnecting") and dev.last_error}
        battery = self.base.battery() or None
        if battery is not None:
            battery["age_s"] = round(self.base.age(now), 3)
        return {"devices": devices, "errors": errors, "battery": battery, "pose_source": self.pose.label}

    def observe(self, timeout: float) -> Observation:
        if self._next is None:
            raise DriverFault("not_open", "observe() before open()")
        deadline = time.monotonic() + timeout
        wait = self._next - time.monotonic()
        if wait > timeout:
            time.sleep(max(timeout, 0.0))
            raise TimeoutError("next observation is not due within the timeout")
        if wait > 0:
            time.sleep(wait)
        now = time.monotonic()
        self._next = max(self._next + self.period, now)
        st = self.base.state()
        # right after the base linked its first frame is at most a stream period away
        first_frame_by = min(deadline, now + self.cfg.stale_after_s)
        while st.frames == 0 and self.base.linked and time.monotonic() < first_frame_by:
            time.sleep(0.01)
            st = self.base.state()
        now = time.monotonic()
        faults = self._faults(now, take=True)
        if faults:
            self.stop()
        pose = self.pose.world_pose(st.pose)
        v, omega = st.velocity
        wind = self.wind.latest(pose, st.velocity)
        if wind is not None:
            self._last_wind = wind
        extra = {"oi_mode": st.mode, "frames": st.frames, "safety_stops": self.base.safety_stops,
                 "corrupt_frames": self.base.parser.corrupt_frames, **self.base.battery()}
        if self.urg is not None and (scan := self.urg.latest()) is not None:
            ranges, angles = scan.ranges, scan.angles
            extra["urg_corrupt"] = self.urg.corrupt
        else:
            ranges, angles = np.zeros(0), np.zeros(0)
        gas, detection = 0.0, False
        if self.gas is not None and (g := self.gas.latest()) is not None:
            gas, detection = g.gas, g.detected
            extra["gas_rs_ohm"] = g.rs_ohm.tolist()
            extra["gas_rs_r0"] = g.rs_r0.tolist()
            extra["gas_warming_up"] = g.warming_up
            if g.out_of_range:
                extra["gas_out_of_range"] = list(g.out_of_range)
        return Observation(t=now, pose=pose, velocity=np.array([v, omega]), wind=self._last_wind.copy(),
                           gas=gas, detection=detection, ranges=ranges, range_angles=angles,
                           faults=faults, extra=extra)

    def act(self, cmd: Command) -> None:
        """Drive Direct (clipped). Refused (wheels stopped) while any fault other than a bump is
        active; during a bump the base only lets the robot back away."""
        if set(self._faults(time.monotonic())) - {"bump"}:
            self.stop()
            return
        try:
            self.base.drive(cmd.v, cmd.omega)
        except DriverFault:
            self.stop()
            raise

    def apply_pose_fix(self, pose) -> None:
        """The robot stands at `pose` (world frame): odometry restarts from it (the agent calls this
        for each pose fix it receives)."""
        self.pose.apply_fix(pose)

    def stop(self) -> None:
        self.base.stop()

    def close(self) -> None:
        self.stop()
        while self._opened:
            part = self._opened.pop()
            try:
                part.close()
            except Exception:
                pass
        self._next = None


__all__ = ["HardwareDriver", "HardwareConfig", "OPEN_WAIT_S", "calibration_r0", "gas_channels", "named_files",
           "validate_config", "STOP"]
