"""Parameters of the formation controller (paper section 3, defaults from section 4.1.3).

One validated, immutable pydantic model. Every bad value becomes a `ConfigError` whose field
is the dotted path of the offending entry (e.g. ``control.mu1``), so a config file error names
the field and the value.

Distances that depend on the wind follow the spacing law (eq 14):

* D1 = law.d1(U), or the fixed ``d1_m`` when given (the paper's evaluation runs, section 4.1.4);
* D2 = ``d2_factor`` * D1, with 1 < d2_factor < 2 (section 3.1: "bigger than D1 and smaller than 2 D1");
* Delta_d = max(``delta_d_m``, ``delta_d_factor`` * D1): the neighbourhood / communication range.
  The paper used Delta_d = 1 m at 5 m/s (D1 = 0.37 m); the factor keeps D2 < Delta_d when a low
  wind makes D1 large. The agent filters its peers by this range.

The wind speed is clamped to the law's fitted range before it is used (outside it eq 9 is an
extrapolation, and at high wind it even turns negative).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from swarmd.errors import ConfigError, config_error
from swarmd.law import EQ9, SpacingLaw

class ControlParams(BaseModel):
    """Gains and distances of the wind-biased potential-field controller (eqs 10-21)."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, allow_inf_nan=False, strict=True, populate_by_name=True
    )

    # --- formation (eqs 10-15, and the hyperball baseline) ---
    #: a name in the formations table (swarmd.control.formations): "line", "hyperball", "staggered"
    formation: str = "line"
    # Config key "d1_m"; attribute d1_fixed_m (the name d1_m is the method D1(U)). None: the law.
    d1_fixed_m: float | None = Field(default=None, gt=0, alias="d1_m")
    d2_factor: float = Field(default=1.5, gt=1, lt=2)
    #: where eq 13's along-wind attraction ends: "d2" as printed, or "delta_d" (default): with
    #: "d2" a robot more than D2 up- or downwind of every neighbour it holds its cross-wind gap
    #: to is never pulled into the line (a stable staircase; see docs/control.md)
    x_reach: Literal["d2", "delta_d"] = "delta_d"
    # Config key "delta_d_m"; attribute delta_d_min_m (delta_d_m is the method Delta_d(U)).
    delta_d_min_m: float = Field(default=1.0, gt=0, alias="delta_d_m")
    delta_d_factor: float = Field(default=2.5, gt=0)  # Delta_d grows as factor * D1 at low wind
    mu1: float = Field(default=2.0, gt=0)  # eq 12, Y repulsion inside D1
    mu2: float = Field(default=1.0, gt=0)  # eq 12, Y attraction between D1 and D2
    mu3: float = Field(default=1.0, gt=0)  # eq 13, X attraction
    # 1/|p_ij|^2 uses max(|p_ij|, softening_factor * D1): bounded forces when robots coincide.
    softening_factor: float = Field(default=0.1, gt=0, lt=1)

    # --- obstacles (eq 16) ---
    c1: float = Field(default=1.0, gt=0)
    n_obs: int = Field(default=2, ge=2)
    obstacle_influence_m: float | None = Field(default=0.15, gt=0)  # clearance; None = no cut-off
    #: divide eq 16's sum by the number of beams M, so c1 = 1 (section 4.1.3) means the same for
    #: a 5-sensor ring and a 682-beam URG (unnormalised, the URG's force swamps eqs 12-13)
    obstacle_per_beam: bool = True
    min_clearance_m: float = Field(default=0.01, gt=0)  # floor of |d| in eq 16 (bounded force)
    robot_radius_m: float = Field(default=0.17, ge=0)  # Roomba: ranges are from the robot centre

    # --- up-wind goal (eq 17), off as in the paper's evaluation runs ---
    upwind: bool = False
    f_th: float = Field(default=0.01, gt=0)  # Fig 17
    alpha: float = Field(default=0.1, gt=0)  # Fig 17

    # --- motion (eqs 19-21) ---
    eta: float = Field(default=0.2, gt=0)  # eq 21
    lam: float = Field(default=0.1, gt=0)  # eq 20, heading gain per control period (see below)
    control_period_s: float = Field(default=0.1, gt=0)  # the period lam is defined per
    damping_per_s: float = Field(default=1.0, ge=0)  # velocity-memory decay added to eq 21
    v_max_mps: float = Field(default=0.1, gt=0)
    omega_max_rps: float = Field(default=1.0, gt=0)
    allow_reverse: bool = False  # forward speed clipped to [0, v_max] (or [-v_max, v_max])
    heading_tolerance_rad: float = Field(default=math.pi / 2, gt=0, le=math.pi)
    force_deadband: float = Field(default=1e-9, ge=0)  # |F| at or below: no heading demand

    # --- wind ---
    calm_wind_mps: float = Field(default=1e-3, ge=0)  # below: keep the last wind direction

    @field_validator("formation")
    @classmethod
    def _formation(cls, v: str) -> str:
        from swarmd.control import formations

        if v not in formations.names():
            raise ValueError(f"must be one of {', '.join(formations.names())}")
        return v

    @field_validator("n_obs")
    @classmethod
    def _n_even(cls, v: int) -> int:
        if v % 2:
            raise ValueError("must be an even integer (eq 16)")
        return v

    @model_validator(mode="after")
    def _fixed_distances(self) -> "ControlParams":
        if self.d1_fixed_m is not None:
            self._check_distances(self.d1_fixed_m, where="fixed d1_m")
        return self

    def __init__(self, **data: Any):
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise config_error(exc, data) from None

    @classmethod
    def from_dict(cls, data: Any, origin: str = "control") -> "ControlParams":
        """Build from a config mapping; errors name ``origin.field``."""
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(origin, data, "control parameters must be a mapping")
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise config_error(exc, data, origin) from None
        except ConfigError as exc:
            raise ConfigError(f"{origin}.{exc.field}", exc.value, exc.reason) from None

    # ------------------------------------------------------------------ distances
    @property
    def lam_per_s(self) -> float:
        """Heading gain in 1/s: lam is the fraction of heading error removed per control period."""
        return self.lam / self.control_period_s

    def distances_for_d1(self, d1):
        """(D1, D2, Delta_d) in metres for a given D1 (a number, or an array of them)."""
        if np.ndim(d1):
            d1 = np.asarray(d1, dtype=float)
            return d1, self.d2_factor * d1, np.maximum(self.delta_d_min_m, self.delta_d_factor * d1)
        d1 = float(d1)
        return d1, self.d2_factor * d1, max(self.delta_d_min_m, self.delta_d_factor * d1)

    def wind_for_law(self, wind_speed, law: SpacingLaw):
        """The wind speed(s) clamped to the law's fitted range (eq 9 is an extrapolation outside)."""
        u = np.asarray(wind_speed, dtype=float)
        if u.dtype.kind not in "fiu" or not np.all(np.isfinite(u)) or np.any(u < 0):
            raise ConfigError("wind_speed_mps", wind_speed, "must be finite numbers >= 0")
        u = np.minimum(np.maximum(u, law.wind_min_mps), law.wind_max_mps)
        return float(u) if u.ndim == 0 else u

    def d1_m(self, wind_speed, law: SpacingLaw = EQ9):
        """D1 (m) for a wind speed (or an array of them): the fixed d1_m if set, else the spacing
        law (eq 14)."""
        if self.d1_fixed_m is not None:
            if np.ndim(wind_speed):
                return np.full(np.shape(wind_speed), float(self.d1_fixed_m))
            return float(self.d1_fixed_m)
        return law.d1(self.wind_for_law(wind_speed, law))

    def d2_m(self, wind_speed, law: SpacingLaw = EQ9):
        """D2 (m) = d2_factor * D1: the reach of the eq 12/13 forces."""
        return self.distances(wind_speed, law)[1]

    def delta_d_m(self, wind_speed, law: SpacingLaw = EQ9):
        """Delta_d (m) = max(delta_d_m, delta_d_factor * D1): who counts as a neighbour."""
        return self.distances(wind_speed, law)[2]

    def distances(self, wind_speed, law: SpacingLaw = EQ9):
        """(D1, D2, Delta_d) in metres for a measured wind speed, or arrays of them for an array
        of speeds (eq 14 and section 3.1)."""
        return self.distances_for_d1(self.d1_m(wind_speed, law))

    def check_law(self, law: SpacingLaw) -> None:
        """Raise ConfigError unless 0 < D1 < D2 < Delta_d holds over the law's whole range."""
        if self.d1_fixed_m is not None:
            return
        lo, hi = law.range_m()
        # D2 - Delta_d is monotonic in D1, so the two ends of the range cover it all.
        for d1 in (lo, hi):
            self._check_distances(d1, where=f"law {law.source!r}, D1 range [{lo:.3f}, {hi:.3f}] m")

    def _check_distances(self, d1: float, where: str) -> None:
        d1, d2, dd = self.distances_for_d1(d1)
        if not d1 > 0:
            raise ConfigError("d1_m", d1, f"D1 must be > 0 ({where})")
        if not d2 < dd:
            raise ConfigError(
                "delta_d_m",
                self.delta_d_min_m,
                f"need D2 < Delta_d, but D1={d1:.3f} m ({where}) gives D2={d2:.3f} m >= "
                f"Delta_d={dd:.3f} m; raise delta_d_m or delta_d_factor above d2_factor",
            )
