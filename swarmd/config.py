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

import copy

import tomllib
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from swarmd.control.params import ControlParams
from swarmd.driver import validate_driver_table
from swarmd.scope import check_cell_size
from swarmd.errors import ConfigError, config_error
from swarmd.files import read_text
from swarmd.keys import check_id
from swarmd.law import SpacingLaw, resolve_law
from swarmd.zenoh_config import ZenohSettings

#: a robot config is about 3 KiB (deploy/robot.example.toml); 1 MiB leaves room for any comment
CONFIG_FILE_LIMIT = 1024 * 1024


class AgentSettings(BaseModel):
    """The `[agent]` table: loop timing and safety limits.

    Every timeout and rate has an upper bound, so that `swarmd --check` refuses a value the loop
    cannot honour (a timeout above threading.TIMEOUT_MAX, about 9.2e9 s, raises in the thread that
    waits on it) or one that would switch a safety rule off in practice. Each bound says why.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    #: control loop rate on hardware (Hz). At least 0.5 Hz: the loop is the only thing that steers,
    #: and a robot at 0.5 m/s (a Create 2's top speed) would drive 1 m between two decisions.
    #: At most 100 Hz: a Roomba streams its sensors at 66 Hz and the URG-04LX scans at 10 Hz.
    rate_hz: float = Field(default=10.0, ge=0.5, le=100)
    #: a peer whose last state is older than this (s, local receive time) is dropped from the table.
    #: At most 60 s: an older position is no neighbour any more (a robot moves up to 30 m in a
    #: minute), and the liveliness lease (zenoh.lease_ms <= 60 s) has removed a lost robot by then.
    peer_timeout_s: float = Field(default=1.5, ge=0.01, le=60)
    #: no observation for this long (s) is a stale-sensor fault: wheels stop. The watchdog thread
    #: checks every stale_sensor_s / 4, so a stall is caught within 1.25 x stale_sensor_s.
    #: At most 2 s: caught within 2.5 s, before systemd's WatchdogSec=3s (deploy/systemd/swarmd.service)
    #: kills the agent with the wheels still turning, and at most 1 m driven blind at 0.5 m/s.
    #: At least 0.05 s: below that the watchdog thread polls faster than every 12.5 ms, a busy loop.
    stale_sensor_s: float = Field(default=0.5, ge=0.05, le=2.0)
    #: a control period longer than this many periods counts as an overrun (and is an event).
    #: At most 100: a loop 100 periods late is a stall, which the watchdog above already handles.
    overrun_factor: float = Field(default=3.0, gt=1, le=100)
    #: lockstep only: how long to wait (s) for the run's members' states of a tick before going on
    #: without them (a member whose token is gone is not waited for). At most 30 s: the sim server
    #: goes on without a robot's command after 30 s (sim.server CMD_TIMEOUT_S), so a longer wait
    #: only stalls every tick of the whole swarm.
    lockstep_peer_wait_s: float = Field(default=30.0, ge=0.01, le=30)
    #: start moving without waiting for a "start" control message (the sim launcher's default);
    #: robot laptops should set false and be started by the supervisor
    autostart: bool = True
    #: feed the systemd watchdog (sd_notify WATCHDOG=1) from the control loop when NOTIFY_SOCKET is set
    watchdog: bool = True
    #: holding position when every peer is lost (the swarm's line cannot be kept alone)
    hold_when_alone: bool = True
    #: dead-man heartbeat (swarm/<s>/heartbeat): move only while a fresh heartbeat was sent within
    #: this many seconds; 0 turns it off. Unset: 1.0 s, or off for driver kind "sim" (lockstep)
    heartbeat_timeout_s: float | None = Field(default=None, ge=0, le=60)
    #: a received wall-clock `t` further than this from the robot's clock is counted and reported (s; 0: off)
    clock_skew_max_s: float = Field(default=2.0, ge=0)
    #: a driver that fails to open is retried this often (s); meanwhile the agent is up, degraded
    driver_retry_s: float = Field(default=2.0, gt=0, le=60)
    #: subscribe to the peers' states by cell (swarmd/scope.py: Zenoh delivers only the
    #: neighbourhood's states); false: every robot's state, as protocol 2 agents did
    scoped: bool = True
    #: the side (m) of the world-fixed grid of cells states are published under; the same for every
    #: robot of a swarm. At least Delta_d's smallest value (control.delta_d_m); unset: that value.
    #: At most 10 km (a grid coarser than any arena is one cell: scoping off in effect).
    cell_m: float | None = Field(default=None, gt=0, le=10_000)

    @field_validator("heartbeat_timeout_s")
    @classmethod
    def _heartbeat(cls, v):
        if v is not None and 0 < v < 0.1:
            raise ConfigError("", v, "must be 0 (off) or at least 0.1 s")
        return v

    def heartbeat_timeout(self, driver_kind: str | None) -> float:
        """The timeout in force (s); 0 when the heartbeat is not required."""
        if self.heartbeat_timeout_s is None:
            return 0.0 if driver_kind == "sim" else 1.0
        return float(self.heartbeat_timeout_s)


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
        return resolve_law(self.law.name, field="law.name")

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
    params = cfg.control_params()  # validate the control table against the law now, not at the first tick
    if cfg.agent.cell_m is not None:
        check_cell_size(cfg.agent.cell_m, params.delta_d_min_m)
    return cfg


def load_config(path: str | Path) -> AgentConfig:
    """Read and validate an agent TOML file."""
    text = read_text(path, "--config", CONFIG_FILE_LIMIT)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("--config", str(path), f"not valid TOML ({exc})") from None
    return load_config_dict(data)


def deep_merge(base: dict, over: dict | None) -> dict:
    """A copy of `base` with `over` laid on it, table by table (nested dicts merge, anything else
    replaces): how overrides (a campaign's world, a trial's, a flag's) apply to a config."""
    out = copy.deepcopy(base)
    for k, v in (over or {}).items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out
