"""World configuration: a plain dict in, a validated pydantic model out.

`WorldConfig.model_validate(d)` and `WorldConfig.from_file(path)` raise `swarmd.errors.ConfigError`
whose field is the dotted path of the bad entry (e.g. ``plume.stability``), never a raw pydantic
error. Every field, its unit and default is listed in docs/world.md.

Defaults describe the paper's large simulated arena (section 4.1.1): 30 m downwind x 40 m
cross-wind, wind 1 m/s blowing towards +x, the source 3 m from the upwind wall on the centre line.
The robots move at most 0.1 m/s, the speed of the paper's simulated robots (section 4.1.1).
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from drivers.sim_protocol import MAX_BEAMS
from swarmd.errors import ConfigError, config_error
from swarmd.files import MIB, read_text
from swarmd.science.coverage import DEFAULT_K_M3PG, DEFAULT_S_TH
from swarmd.science.dispersion import STABILITY_CLASSES, parse_stability

#: URG-04LX angular resolution is 360/1024 degrees; its 683 beams span 682 such steps.
URG_FOV_RAD = 682 * 2.0 * math.pi / 1024.0
URG_BEAMS = 683
#: a world file is under 2 KiB; obstacle polygons by the thousand still fit in 4 MiB
WORLD_FILE_LIMIT = 4 * MIB


class _Model(BaseModel):
    #: no NaN or inf anywhere in a world (TOML reads 1e999 as inf): every number is a finite one
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


def _finite(name: str, v: float) -> float:
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite")
    return v


class ArenaConfig(_Model):
    width_m: float = Field(30.0, gt=0)  # extent along x: the arena is [0, width_m] x [0, height_m]
    height_m: float = Field(40.0, gt=0)
    #: obstacle polygons, each a list of >= 3 [x, y] vertices (m), in order (either winding)
    obstacles: list[list[tuple[float, float]]] = Field(default_factory=list)
    #: ROS map_server YAML of an occupancy grid (relative paths: cwd first, then sim/maps/)
    map: str | None = None
    #: map cells neither free nor occupied (between the two thresholds) block robots and beams
    unknown_is_occupied: bool = True

    @field_validator("obstacles")
    @classmethod
    def _check_polygons(cls, polys):
        for i, poly in enumerate(polys):
            if len(poly) < 3:
                raise ValueError(f"obstacle {i} has {len(poly)} vertices, a polygon needs >= 3")
            for x, y in poly:
                if not (math.isfinite(x) and math.isfinite(y)):
                    raise ValueError(f"obstacle {i} has a non-finite vertex ({x}, {y})")
        return polys


class WindConfig(_Model):
    speed_mps: float = Field(1.0, ge=0)
    #: direction the air moves TO, world frame, CCW from +x (rad)
    direction_rad: float = 0.0
    #: standard deviation of the slow direction meander (rad); 0 = steady wind
    meander_amplitude_rad: float = Field(0.0, ge=0)
    #: correlation time of the meander (s): an Ornstein-Uhlenbeck process on the direction
    meander_tau_s: float = Field(20.0, gt=0)
    #: "uniform": the values above everywhere; "plume": the wind grids of a frames file
    source: Literal["uniform", "plume"] = "uniform"

    @field_validator("direction_rad")
    @classmethod
    def _fin(cls, v):
        return _finite("direction_rad", v)


class FilamentConfig(_Model):
    """Parameters of the filament (puff) plume after Farrell et al. (2002)."""

    release_rate_hz: float = Field(10.0, gt=0)  # puffs released per second
    #: puff mass (g); None = plume.release_gps / release_rate_hz so Q is the same in all models
    puff_mass_g: float | None = Field(None, gt=0)
    initial_radius_m: float = Field(0.05, gt=0)  # puff standard deviation at release
    growth_m2ps: float = Field(0.01, ge=0)  # radius^2 grows by this per second
    #: coloured-noise perturbation of the advection velocity, same for all puffs (m/s, s)
    meander_std_mps: float = Field(0.25, ge=0)
    meander_tau_s: float = Field(3.0, gt=0)
    #: relative dispersion: each puff's own random walk, diffusivity (m^2/s)
    diffusivity_m2ps: float = Field(0.005, ge=0)
    max_puffs: int = Field(3000, gt=0)
    #: a puff contributes nothing beyond this many radii, so clean air reads exactly 0
    cutoff_sigmas: float = Field(3.0, gt=0)


class PlumeConfig(_Model):
    model: Literal["gaussian", "filament", "file"] = "gaussian"
    source_xy: tuple[float, float] = (3.0, 20.0)
    release_gps: float = Field(0.01, gt=0)  # Q, g/s (paper Fig 2: 0.01 g/s)
    #: Briggs (1973) class of Table 1 (aliases such as "EF" or "f" are accepted)
    stability: str = "E-F"
    #: sensor sensitivity k of eq 2 (m^3/g). Default: swarmd.science.coverage.DEFAULT_K_M3PG, the
    #: value the science part found to reproduce the paper's spacing law (the paper prints 1e5).
    k: float = Field(DEFAULT_K_M3PG, gt=0)
    #: eq 1 diverges at the source and in still air: floors on the downwind distance and speed
    min_downwind_m: float = Field(0.1, gt=0)
    min_speed_mps: float = Field(0.1, gt=0)
    filament: FilamentConfig = Field(default_factory=FilamentConfig)
    #: frames file (.npz, layout in docs/world.md); required when model == "file"
    path: str | None = None
    end: Literal["loop", "clamp"] = "loop"
    time_interp: Literal["linear", "hold"] = "linear"

    @field_validator("stability", mode="before")
    @classmethod
    def _stability(cls, v):
        try:
            return parse_stability(v)
        except ConfigError:
            raise ValueError(f"unknown stability class, expected one of {', '.join(STABILITY_CLASSES)}") from None

    @field_validator("source_xy")
    @classmethod
    def _src(cls, v):
        return (_finite("x", v[0]), _finite("y", v[1]))

    @model_validator(mode="after")
    def _need_path(self):
        if self.model == "file" and not self.path:
            raise ConfigError("path", self.path, "required when plume.model is 'file'")
        return self


class RobotConfig(_Model):
    radius_m: float = Field(0.1, gt=0)  # a Roomba is 0.17 m
    v_max_mps: float = Field(0.1, gt=0)  # the paper's simulated robots (section 4.1.1)
    omega_max_rps: float = Field(1.0, gt=0)
    a_max_mps2: float = Field(0.2, gt=0)
    alpha_max_rps2: float = Field(2.0, gt=0)


class GasConfig(_Model):
    tau_s: float = Field(0.3, ge=0)  # first-order response time constant; 0 = instantaneous
    noise_std: float = Field(0.0, ge=0)  # additive Gaussian noise on the reading (g/m^3)
    #: detection rises when the reading exceeds this (g/m^3). None = S_th / plume.k, the
    #: concentration at which eq 2 reaches the paper's threshold S_th = 0.35 (section 2.3)
    threshold: float | None = Field(None, gt=0)
    #: ...and clears below threshold * (1 - hysteresis_fraction)
    hysteresis_fraction: float = Field(0.25, ge=0, lt=1)


class LaserConfig(_Model):
    enabled: bool = True
    #: at most the lockstep wire's limit (drivers.sim_protocol.MAX_BEAMS): a scan of more beams
    #: would be refused by every sim driver, so every trial would fail
    beams: int = Field(URG_BEAMS, ge=1, le=MAX_BEAMS)
    fov_rad: float = Field(URG_FOV_RAD, gt=0, le=2 * math.pi)
    range_min_m: float = Field(0.02, ge=0)
    range_max_m: float = Field(5.6, gt=0)
    noise_std_m: float = Field(0.0, ge=0)

    @model_validator(mode="after")
    def _ranges(self):
        if self.range_min_m >= self.range_max_m:
            raise ConfigError("range_min_m", self.range_min_m, "must be below laser.range_max_m")
        return self


class AnemometerConfig(_Model):
    noise_std_mps: float = Field(0.0, ge=0)


class PoseSensorConfig(_Model):
    noise_std_m: float = Field(0.0, ge=0)
    noise_std_rad: float = Field(0.0, ge=0)


class WorldConfig(_Model):
    dt: float = Field(0.1, gt=0)
    arena: ArenaConfig = Field(default_factory=ArenaConfig)
    wind: WindConfig = Field(default_factory=WindConfig)
    plume: PlumeConfig = Field(default_factory=PlumeConfig)
    robot: RobotConfig = Field(default_factory=RobotConfig)
    gas: GasConfig = Field(default_factory=GasConfig)
    laser: LaserConfig = Field(default_factory=LaserConfig)
    anemometer: AnemometerConfig = Field(default_factory=AnemometerConfig)
    pose: PoseSensorConfig = Field(default_factory=PoseSensorConfig)

    @classmethod
    def model_validate(cls, obj, *args, **kwargs) -> "WorldConfig":
        """Validate a dict; a bad entry raises ConfigError naming its dotted path and value."""
        if isinstance(obj, cls):
            return obj
        if obj is None:
            obj = {}
        if not isinstance(obj, dict):
            raise ConfigError("world", obj, "a world config must be a mapping")
        try:
            return super().model_validate(obj, *args, **kwargs)
        except ValidationError as exc:
            raise config_error(exc, obj) from None

    @classmethod
    def from_file(cls, path: str | Path) -> "WorldConfig":
        """Load a world config file: .toml or .json (the whole file is the world table).

        Relative `plume.path` and `arena.map` are looked up in the working directory first,
        then next to the config file.
        """
        p = Path(path)
        suffix = p.suffix.lower()
        if suffix not in (".toml", ".json"):
            raise ConfigError("world.path", str(path), "a world config is a .toml or .json file")
        text = read_text(p, "world.path", WORLD_FILE_LIMIT)
        try:
            data = tomllib.loads(text) if suffix == ".toml" else json.loads(text)
        except (tomllib.TOMLDecodeError, ValueError) as exc:  # JSONDecodeError is a ValueError
            raise ConfigError("world.path", str(path), f"not valid {suffix[1:].upper()}: {exc}") from None
        if isinstance(data, dict):
            _resolve_beside(data, ("plume", "path"), p.parent)
            _resolve_beside(data, ("arena", "map"), p.parent)
        return cls.model_validate(data)

    def gas_threshold(self) -> float:
        """Detection threshold in g/m^3 (gas.threshold, or S_th / plume.k when unset)."""
        return self.gas.threshold if self.gas.threshold is not None else DEFAULT_S_TH / self.plume.k

    def gas_release_level(self) -> float:
        """Reading below which a detection clears (hysteresis)."""
        return self.gas_threshold() * (1.0 - self.gas.hysteresis_fraction)


def _resolve_beside(data: dict, keys: tuple[str, str], base: Path) -> None:
    """A relative file path in a config file that exists next to the file is taken from there."""
    section = data.get(keys[0])
    if not isinstance(section, dict) or not isinstance(section.get(keys[1]), str):
        return
    rel = Path(section[keys[1]])
    if not rel.is_absolute() and not rel.exists() and (base / rel).exists():
        section[keys[1]] = str(base / rel)
