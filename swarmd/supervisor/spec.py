"""Campaign specs: a TOML file in, a validated, immutable model out.

A spec names the world (arena or map, source, wind, stability, plume models), the swarm (robot
counts, formations, D1 values, release region), the trial rules (time limit after the formation is
established, success rule) and a master seed. Every list under [sweep]-like fields (plume.models,
wind.speeds_mps, swarm.robots, swarm.formations, swarm.d1_m) is one axis of the Cartesian product
of configurations; each configuration is repeated `repetitions` times.

Any bad entry raises `ConfigError` whose field is the dotted path (e.g. ``swarm.d1_m[2]``).
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from swarmd.control import formations as formation_table
from swarmd.control.params import ControlParams
from swarmd.errors import ConfigError, config_error
from swarmd.rules import check_rule, check_s_th
from swarmd.files import MIB, read_text
from swarmd.keys import check_id
from swarmd.zenoh_config import ZenohSettings

SPEC_SCHEMA = "swarmd.campaign/1"
#: a campaign spec is 1-3 KiB (experiments/*.toml); 1 MiB leaves room for any obstacle list
SPEC_FILE_LIMIT = 1 * MIB
#: simulated seconds one trial may last at most (a day: 864 000 ticks at dt = 0.1 s). The paper's
#: trials last minutes; a larger value would let one trial hold a campaign for days.
MAX_TRIAL_S = 86400.0
#: robot radius (m) assumed where a spec names none: the simulator's default body in sim mode,
#: the controller's (a Roomba) in hardware mode
SIM_ROBOT_RADIUS_M = 0.1


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class ArenaSpec(_Model):
    """The rectangle [0, width_m] x [0, height_m] (x downwind for direction 0), or a map."""

    width_m: float = Field(30.0, gt=0)
    height_m: float = Field(40.0, gt=0)
    #: ROS map_server YAML of an occupancy grid; passed to the simulator's arena.map
    map: str | None = None
    obstacles: list[list[tuple[float, float]]] = Field(default_factory=list)


class SourceSpec(_Model):
    xy: tuple[float, float] = (3.0, 20.0)
    release_gps: float = Field(0.01, gt=0)


class WindSpec(_Model):
    speeds_mps: list[float] = Field(default_factory=lambda: [0.5], min_length=1)
    #: direction the air moves TO, world frame, CCW from +x (rad)
    direction_rad: float = 0.0
    stability: Literal["A-B", "C", "D", "E-F"] = "E-F"

    @field_validator("speeds_mps")
    @classmethod
    def _positive(cls, v: list[float]) -> list[float]:
        for i, s in enumerate(v):
            if not s > 0:
                raise ConfigError(f"[{i}]", s, "a wind speed must be > 0 m/s")
        if len(set(v)) != len(v):
            raise ConfigError("", v, "wind speeds must be distinct")
        return v


class PlumeSpec(_Model):
    models: list[Literal["gaussian", "filament", "file"]] = Field(
        default_factory=lambda: ["gaussian"], min_length=1
    )
    #: frames file, required when "file" is among the models
    path: str | None = None

    @model_validator(mode="after")
    def _path(self):
        if "file" in self.models and not self.path:
            raise ConfigError("path", None, "plume model 'file' needs plume.path")
        if len(set(self.models)) != len(self.models):
            raise ConfigError("models", self.models, "plume models must be distinct")
        return self


class ReleaseRegion(_Model):
    """Robots start at uniform random positions in this rectangle (world frame, m)."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float

    @model_validator(mode="after")
    def _order(self):
        if not self.xmin < self.xmax:
            raise ConfigError("xmax", self.xmax, f"must be > xmin ({self.xmin})")
        if not self.ymin < self.ymax:
            raise ConfigError("ymax", self.ymax, f"must be > ymin ({self.ymin})")
        return self

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.xmin, self.xmax, self.ymin, self.ymax)


def _range(v, name: str) -> list[float]:
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
            or not v[0] < v[1]):
        raise ConfigError(name, v, "must be [lo, hi] with finite numbers lo < hi (m)")
    return [float(v[0]), float(v[1])]


class SourceRegion(_Model):
    """Where the source lies relative to the centre of the swarm's release box, in the wind frame
    (m): `upwind_m` its distance upwind of that centre, `crosswind_m` its offset across the wind
    (positive to the left of the wind). Each trial draws one offset uniformly in this rectangle
    (from its seed) and releases the swarm so that the source sits there."""

    upwind_m: list[float]
    crosswind_m: list[float]

    @field_validator("upwind_m", "crosswind_m", mode="before")
    @classmethod
    def _lohi(cls, v):
        return _range(v, "")


class SwarmSpec(_Model):
    robots: list[int] = Field(default_factory=lambda: [5], min_length=1)
    #: names in the formations table (swarmd.control.formations)
    formations: list[str] = Field(default_factory=lambda: ["line", "hyperball"], min_length=1)
    #: neighbour spacing values: numbers (m) or "law" (D1 = law(U), eq 14)
    d1_m: list[float | str] = Field(default_factory=lambda: ["law"], min_length=1)
    law: str = "eq9"
    #: where the robots start (world frame); required unless source_region places the release
    release_region: ReleaseRegion | None = None
    #: None: robots start anywhere in release_region. A number s: each trial places a compact
    #: s x s box uniformly at random inside release_region (drawn from the trial's seed) and
    #: the robots start in that box ("released randomly in one part of the environment")
    release_box_m: float | None = Field(None, gt=0)
    #: instead of release_region: the source's position relative to the release box (needs
    #: release_box_m); each trial's box is placed so the source lies at an offset drawn in it
    source_region: SourceRegion | None = None
    #: extra controller parameters (swarmd.control.ControlParams fields) for every agent
    control: dict[str, Any] = Field(default_factory=dict)
    #: extra controller parameters for the trials of one formation: {formation: {field: value}}
    formation_control: dict[str, dict[str, Any]] = Field(default_factory=dict)

    @field_validator("formations")
    @classmethod
    def _formations(cls, v: list[str]) -> list[str]:
        for i, name in enumerate(v):
            if not isinstance(name, str) or name not in formation_table.names():
                raise ConfigError(f"[{i}]", name, f"must be one of {', '.join(formation_table.names())}")
        if len(set(v)) != len(v):
            raise ConfigError("", v, "formations must be distinct")
        return v

    @field_validator("formation_control")
    @classmethod
    def _fcontrol(cls, v: dict) -> dict:
        for name in v:
            if name not in formation_table.names():
                raise ConfigError(f"{name}", name, f"is not a formation: one of {', '.join(formation_table.names())}")
        return v

    @field_validator("robots")
    @classmethod
    def _robots(cls, v: list[int]) -> list[int]:
        for i, n in enumerate(v):
            if isinstance(n, bool) or not 1 <= n <= 200:
                raise ConfigError(f"[{i}]", n, "robot count must be an integer in 1..200")
        if len(set(v)) != len(v):
            raise ConfigError("", v, "robot counts must be distinct")
        return v

    @field_validator("d1_m", mode="before")
    @classmethod
    def _d1(cls, v):
        if not isinstance(v, list):
            raise ConfigError("", v, 'must be a list of numbers (m) or "law"')
        out: list[float | str] = []
        for i, d in enumerate(v):
            if d == "law":
                out.append("law")
            elif isinstance(d, (int, float)) and not isinstance(d, bool) and math.isfinite(d) and d > 0:
                out.append(float(d))
            else:
                raise ConfigError(f"[{i}]", d, 'must be a number > 0 (m) or "law"')
        if len(set(out)) != len(out):
            raise ConfigError("", v, "D1 values must be distinct")
        return out

    @field_validator("law")
    @classmethod
    def _law(cls, v: str) -> str:
        from swarmd.law import resolve_law

        resolve_law(v, field="law")  # raises ConfigError naming the file problem
        return v

    @model_validator(mode="after")
    def _control(self):
        """The control table as every agent validates it when it starts (with the law), and with
        each fixed D1 of the sweep as the agents get it at each trial's reset."""
        from swarmd.law import resolve_law

        law = resolve_law(self.law, field="law")
        control = dict(self.control)
        params = _control_params(control, "control")
        _check_law(params, law, "control")
        for name, extra in self.formation_control.items():
            if not isinstance(extra, dict):
                raise ConfigError(f"formation_control.{name}", extra, "must be a table of control parameters")
            fparams = _control_params({**control, **extra, "formation": name}, f"formation_control.{name}")
            _check_law(fparams, law, f"formation_control.{name}")
        for i, d1 in enumerate(self.d1_m):
            if d1 != "law":
                try:
                    ControlParams.from_dict({**control, "d1_m": d1}, origin="control")
                except ConfigError as exc:
                    raise ConfigError(f"d1_m[{i}]", d1, f"with the control table: {exc.field}: {exc.reason}") from None
        if self.source_region is not None:
            if self.release_region is not None:
                raise ConfigError("source_region", self.source_region.model_dump(),
                                  "give release_region or source_region, not both")
            if self.release_box_m is None:
                raise ConfigError("source_region", self.source_region.model_dump(), "needs release_box_m")
        elif self.release_region is None:
            raise ConfigError("release_region", None, "required (or give source_region and release_box_m)")
        return self

    def control_for(self, formation: str) -> dict:
        """The extra control parameters of one formation's trials (formation_control)."""
        return dict(self.formation_control.get(formation, {}))


def _control_params(control: dict, origin: str) -> ControlParams:
    return ControlParams.from_dict(control, origin=origin)


def _check_law(params: ControlParams, law, origin: str) -> None:
    try:
        params.check_law(law)
    except ConfigError as exc:
        raise ConfigError(f"{origin}.{exc.field}", exc.value, exc.reason) from None


class EstablishedSpec(_Model):
    """When a formation counts as established (docs/experiments.md, swarmd.supervisor.established)."""

    #: line: every neighbour gap within this fraction of D1 (formation_error gap_max_rel_error)
    gap_max_rel_error: float = Field(0.3, gt=0)
    #: line: along-wind spread at most this many D1
    spread_max_d1: float = Field(0.5, gt=0)
    #: hyperball: every robot's nearest neighbour within this fraction of D1
    nn_max_rel_error: float = Field(0.3, gt=0)
    #: the condition must hold this long (s); the formation time is the end of that stretch
    hold_s: float = Field(2.0, ge=0, le=MAX_TRIAL_S)
    #: "shape": each formation's own test above; "settled": one group and no robot moving (the
    #: same for every formation, swarmd.control.formations)
    rule: Literal["shape", "settled"] = "shape"
    #: settled: the largest mean speed a robot may keep through the hold (m/s)
    settle_mps: float = Field(0.02, gt=0)


class TrialSpec(_Model):
    #: seconds after the formation is established: the window every rule judges
    time_limit_s: float = Field(60.0, gt=0, le=MAX_TRIAL_S)
    #: a formation not established after this long: the trial fails (established = False)
    max_formation_s: float = Field(600.0, gt=0, le=MAX_TRIAL_S)
    #: the rule (swarmd.rules) whose verdict is the trial's success; all are recorded and reported
    success: str = "any-robot"
    #: S_th of the fused and per-robot rules
    s_th: float = Field(0.35, gt=0, lt=1)
    #: score each recorded formation against a grid of virtual sources over swarm.source_region
    #: (Gaussian plume under a steady wind only), at this spacing (m); 0 = no
    virtual_spacing_m: float = Field(0.25, ge=0)
    record_trajectory: bool = True
    #: keep every n-th tick of the trajectory (1 = all)
    trajectory_stride: int = Field(1, ge=1)
    established: EstablishedSpec = Field(default_factory=EstablishedSpec)

    @field_validator("success")
    @classmethod
    def _rule(cls, v):
        return check_rule(v, "")

    @field_validator("s_th")
    @classmethod
    def _sth(cls, v):
        return check_s_th(v, "")


class HardwareWindSpec(_Model):
    """The wind the supervisor broadcasts on swarm/<s>/wind during a hardware campaign."""

    #: "trial": each trial's configured wind (its speed, wind.direction_rad), as the paper's
    #: experiments broadcast it; "serial": an NMEA 0183 MWV anemometer on this machine; "none":
    #: another process publishes it (`swarm wind`)
    source: Literal["trial", "serial", "none"] = "trial"
    port: str | None = None
    baud: int = Field(4800, gt=0)
    #: the anemometer's bow (its 0 degrees) in the world frame, rad CCW from +x
    heading_rad: float = 0.0
    #: messages per second (the agents call wind older than 3 s stale)
    rate_hz: float = Field(5.0, ge=0.5, le=50)

    @model_validator(mode="after")
    def _port(self):
        if self.source == "serial" and not self.port:
            raise ConfigError("port", self.port, "required when hardware.wind.source is 'serial'")
        return self


class HardwareSpec(_Model):
    """Real robots: the swarm id and robot ids the agents run with, and the Zenoh session."""

    swarm_id: str = "swarm"
    robot_ids: list[str] = Field(default_factory=list)
    zenoh: ZenohSettings = Field(default_factory=ZenohSettings)
    #: seconds to wait for every robot's liveliness token before a trial. At most an hour: robots
    #: that have not joined by then are not coming, and the operator should look.
    join_timeout_s: float = Field(30.0, gt=0, le=3600)
    #: true: the operator also confirms every result before it is stored
    confirm_results: bool = False
    #: true: each trial lists every robot's release pose (drawn from the trial's seed in the
    #: release region), the operator places them, and the supervisor sends each its pose fix
    place_robots: bool = True
    #: release poses are at least this far apart, centre to centre (m)
    min_separation_m: float = Field(0.4, gt=0)
    #: the dead-man heartbeat's period while the campaign runs (s; the robots' timeout is 1 s)
    heartbeat_period_s: float = Field(0.2, gt=0, le=2.0)
    #: seconds to wait for every robot to acknowledge a command or a pose fix
    ack_timeout_s: float = Field(5.0, gt=0)
    wind: HardwareWindSpec = Field(default_factory=HardwareWindSpec)

    @field_validator("swarm_id")
    @classmethod
    def _sid(cls, v: str) -> str:
        return check_id("swarm_id", v)

    @field_validator("robot_ids")
    @classmethod
    def _rids(cls, v: list[str]) -> list[str]:
        for i, r in enumerate(v):
            try:
                check_id("robot_id", r)
            except ConfigError as exc:
                raise ConfigError(f"[{i}]", r, exc.reason) from None
        return v


class CampaignSpec(_Model):
    schema_: Literal["swarmd.campaign/1"] = Field(SPEC_SCHEMA, alias="schema")
    name: str
    description: str = ""
    master_seed: int = Field(ge=0, lt=2**63)
    repetitions: int = Field(20, ge=1, le=100000)
    mode: Literal["sim", "hardware"] = "sim"
    #: "per-configuration": seed from (master, configuration, repetition), as the issue asks;
    #: "paired": seed from (master, world, robots, repetition) so every formation and D1 of
    #: one repetition starts from the same release positions (common random numbers)
    seeding: Literal["per-configuration", "paired"] = "per-configuration"
    arena: ArenaSpec = Field(default_factory=ArenaSpec)
    source: SourceSpec = Field(default_factory=SourceSpec)
    wind: WindSpec = Field(default_factory=WindSpec)
    plume: PlumeSpec = Field(default_factory=PlumeSpec)
    swarm: SwarmSpec
    trial: TrialSpec = Field(default_factory=TrialSpec)
    #: further simulator WorldConfig overrides (gas, robot, laser, filament...), merged last
    world: dict[str, Any] = Field(default_factory=dict)
    hardware: HardwareSpec | None = None

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, populate_by_name=True)

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not v or len(v) > 120 or any(ch in v for ch in "\n\r\t"):
            raise ConfigError("", v, "must be 1-120 characters on one line")
        return v

    @model_validator(mode="after")
    def _geometry(self):
        w, h = self.arena.width_m, self.arena.height_m
        x, y = self.source.xy
        if self.arena.map is None and not (0 <= x <= w and 0 <= y <= h):
            raise ConfigError("source.xy", [x, y], f"outside the arena [0, {w:g}] x [0, {h:g}]")
        r = self.swarm.release_region
        if r is not None:
            if self.arena.map is None and not (0 <= r.xmin and r.xmax <= w and 0 <= r.ymin and r.ymax <= h):
                raise ConfigError(
                    "swarm.release_region", list(r.as_tuple()), f"outside the arena [0, {w:g}] x [0, {h:g}]"
                )
            box = self.swarm.release_box_m
            if box is not None and (box > r.xmax - r.xmin or box > r.ymax - r.ymin):
                raise ConfigError("swarm.release_box_m", box, "larger than the release region")
        else:
            self._check_source_region()
        self._check_d1_bodies()
        self._check_ranges()
        if self.mode == "hardware":
            if self.hardware is None:
                raise ConfigError("hardware", None, "mode 'hardware' needs a [hardware] table")
            if len(self.swarm.robots) != 1:
                raise ConfigError("swarm.robots", self.swarm.robots, "hardware mode runs one robot count")
            if self.hardware.robot_ids and len(self.hardware.robot_ids) != self.swarm.robots[0]:
                raise ConfigError(
                    "hardware.robot_ids",
                    self.hardware.robot_ids,
                    f"lists {len(self.hardware.robot_ids)} robots but swarm.robots is {self.swarm.robots[0]}",
                )
        return self

    def robot_radius_m(self) -> float:
        """The robot's radius: [world.robot] radius_m, else the simulator's default body (sim) or
        the controller's robot_radius_m (hardware)."""
        robot = self.world.get("robot") if isinstance(self.world, dict) else None
        if isinstance(robot, dict) and isinstance(robot.get("radius_m"), (int, float)):
            return float(robot["radius_m"])
        if self.mode == "hardware":
            return float(ControlParams.from_dict(dict(self.swarm.control)).robot_radius_m)
        return SIM_ROBOT_RADIUS_M

    def _check_d1_bodies(self) -> None:
        """No D1 below the robot's diameter: the bodies would touch before the spacing is reached."""
        from swarmd.law import resolve_law

        diameter = 2.0 * self.robot_radius_m()
        law = resolve_law(self.swarm.law)
        for i, d1 in enumerate(self.swarm.d1_m):
            if d1 == "law":
                for u in self.wind.speeds_mps:
                    v = float(law.d1(min(max(u, law.wind_min_mps), law.wind_max_mps)))
                    if v < diameter:
                        raise ConfigError(f"swarm.d1_m[{i}]", d1, f"the law gives D1 = {v:.3g} m at {u:g} m/s, below "
                                          f"the robot's diameter {diameter:g} m")
            elif d1 < diameter:
                raise ConfigError(f"swarm.d1_m[{i}]", d1, f"below the robot's diameter {diameter:g} m")

    def _check_source_region(self) -> None:
        """Every release box the source region implies lies inside the arena."""
        sr = self.swarm.source_region
        w, h = self.arena.width_m, self.arena.height_m
        half = 0.5 * float(self.swarm.release_box_m)
        for corner in release_corners(self):
            x, y = corner
            if not (half <= x <= w - half and half <= y <= h - half):
                raise ConfigError("swarm.source_region", sr.model_dump(),
                                  f"puts the swarm's {2 * half:g} m release box at ({x:.2f}, {y:.2f}), outside the "
                                  f"arena [0, {w:g}] x [0, {h:g}]")

    def _check_ranges(self) -> None:
        """A formation that needs a wider neighbourhood (formations table range_d1) gets it."""
        from swarmd.law import resolve_law

        law = resolve_law(self.swarm.law)
        for name in self.swarm.formations:
            need = formation_table.get(name).range_d1
            if need is None:
                continue
            control = {**self.swarm.control, **self.swarm.control_for(name)}
            params = ControlParams.from_dict({k: v for k, v in control.items() if k != "d1_m"})
            for n in self.swarm.robots:
                for d1 in self.swarm.d1_m:
                    for u in self.wind.speeds_mps:
                        d = params.distances_for_d1(float(law.d1(min(max(u, law.wind_min_mps), law.wind_max_mps)))
                                                    if d1 == "law" else float(d1))
                        if d[2] < need(n) * d[0]:
                            raise ConfigError(f"swarm.formation_control.{name}.delta_d_factor",
                                              control.get("delta_d_factor", params.delta_d_factor),
                                              f"{n} robots in the {name} formation need Delta_d >= {need(n):.2f} D1 "
                                              f"(D1 = {d[0]:.3g} m gives Delta_d = {d[2]:.3g} m)")

    # ----------------------------------------------------------------- derived
    def canonical_json(self) -> str:
        return json.dumps(self.model_dump(mode="json", by_alias=True), sort_keys=True, separators=(",", ":"))

    def sha256(self) -> str:
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()

    def with_repetitions(self, n: int) -> "CampaignSpec":
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError("--repeats", n, "must be an integer >= 1")
        return self.model_copy(update={"repetitions": n})


def release_corners(spec: CampaignSpec) -> list[tuple[float, float]]:
    """Centres of the release box at the four corners of swarm.source_region (world frame)."""
    sr = spec.swarm.source_region
    th = spec.wind.direction_rad
    e = (math.cos(th), math.sin(th))
    n = (-e[1], e[0])
    sx, sy = spec.source.xy
    return [(sx + d * e[0] - c * n[0], sy + d * e[1] - c * n[1]) for d in sr.upwind_m for c in sr.crosswind_m]


def _error(exc: ValidationError, data: Any) -> ConfigError:
    err = config_error(exc, data)
    field = err.field.replace("schema_", "schema")
    return ConfigError(field if field != "config" else "spec", err.value, err.reason)


def spec_from_dict(data: Any) -> CampaignSpec:
    """Validate a mapping (the parsed TOML)."""
    if not isinstance(data, dict):
        raise ConfigError("spec", data, "a campaign spec must be a table")
    try:
        return CampaignSpec.model_validate(data)
    except ValidationError as exc:
        raise _error(exc, data) from None


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a TOML campaign spec."""
    text = read_text(path, "spec", SPEC_FILE_LIMIT)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("spec", str(path), f"not valid TOML ({exc})") from None
    return spec_from_dict(data)
