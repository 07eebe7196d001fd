"""The robot agent's configuration: one TOML file, validated by pydantic.

    robot_id = "r01"
    swarm_id = "lab"
    [driver]   kind = "sim" | "hardware" (+ the driver's own fields, see docs/hardware.md)
    [law]      name = "eq9" | "eq8" | "/path/to/law.json"
    [control]  swarmd.control.ControlParams fields (docs/control.md)
    [zenoh]    swarmd.zenoh_config.ZenohSettings fields (docs/deploy.md)
    [agent]    AgentSettings below

Every error is a ConfigError naming the dotted field and its value, e.g.
``control.mu1='-1': must be > 0``.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from swarmd.control.params import ControlParams
from swarmd.driver import validate_driver_table
from swarmd.errors import ConfigError, config_error
from swarmd.keys import check_id
from swarmd.law import SpacingLaw, resolve_law
from swarmd.zenoh_config import ZenohSettings


class AgentSettings(BaseModel):
    """The `[agent]` table: loop timing and safety limits."""

    model_config = ConfigDict(extra="forbid")

    rate_hz: float = Field(default=10.0, gt=0, le=100)  # control loop rate on hardware
    #: a peer whose last state is older than this (s, local receive time) is dropped from the table
    peer_timeout_s: float = Field(default=1.5, gt=0)
    #: no observation for this long (s) is a stale-sensor fault: wheels stop
    stale_sensor_s: float = Field(default=0.5, gt=0)
    #: a control period longer than this many periods counts as an overrun (and is an event)
    overrun_factor: float = Field(default=3.0, gt=1)
    #: lockstep only: how long to wait (s) for the peers' states of a tick before going on without them
    lockstep_peer_wait_s: float = Field(default=30.0, gt=0)
    #: start moving without waiting for a "start" control message (the sim launcher's default);
    #: robot laptops should set false and be started by the supervisor
    autostart: bool = True
    #: feed the systemd watchdog (sd_notify WATCHDOG=1) from the control loop when NOTIFY_SOCKET is set
    watchdog: bool = True
    #: holding position when every peer is lost (the swarm's line cannot be kept alone)
    hold_when_alone: bool = True


class LawSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = "eq9"


class AgentConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True)

    robot_id: str
    swarm_id: str = "swarm"
    driver: dict[str, Any] = Field(default_factory=lambda: {"kind": "sim"})
    law: LawSettings = Field(default_factory=LawSettings)
    control: dict[str, Any] = Field(default_factory=dict)
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)
    agent: AgentSettings = Field(default_factory=AgentSettings)

    @field_validator("robot_id", "swarm_id")
    @classmethod
    def _ids(cls, v, info):
        check_id(info.field_name, v)
        return v

    # Derived, validated objects
    def spacing_law(self) -> SpacingLaw:
        try:
            return resolve_law(self.law.name)
        except ConfigError as exc:
            raise ConfigError("law.name", self.law.name, exc.reason) from None

    def control_params(self) -> ControlParams:
        params = ControlParams.from_dict(self.control, origin="control")
        params.check_law(self.spacing_law())
        return params


def load_config_dict(data: Any, origin: str = "config") -> AgentConfig:
    """Validate a config mapping; the ConfigError names the dotted field and the value.

    The [driver] table is checked against its kind in the core's table of driver kinds
    (swarmd.driver), which the `drivers` package fills when imported."""
    if not isinstance(data, dict):
        raise ConfigError(origin, type(data).__name__, "must be a TOML table")
    try:
        cfg = AgentConfig.model_validate(data)
    except ValidationError as exc:
        raise config_error(exc, data) from None
    validate_driver_table(cfg.driver)
    cfg.control_params()  # validate the control table against the law now, not at the first tick
    return cfg


def load_config(path: str | Path) -> AgentConfig:
    """Read and validate an agent TOML file."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError("--config", str(path), f"cannot read ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("--config", str(path), f"not valid TOML ({exc})") from None
    return load_config_dict(data)
