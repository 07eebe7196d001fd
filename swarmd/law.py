"""The spacing law D1 = f(U) of the seed paper, section 2.4.

f(U) = a * exp(-b * U) + c * U + d, with U the mean wind speed in m/s and f in metres.
Eq 9 (a = 2.28, b = 2.3, c = -0.03, d = 0.52) is the built-in default. A law fitted by
`swarm fit-law` is written as a small JSON file that a robot's config can name.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from swarmd.errors import ConfigError
from swarmd.files import read_text

LAW_SCHEMA = "swarmd.spacing-law/1"


#: a law file is a few hundred bytes (a fitted one with its sweep in `meta`, about 11 KiB)
LAW_FILE_LIMIT = 1024 * 1024
#: wind speeds a law may be fitted over (m/s): calm air to well past a storm (Beaufort 12 is 33 m/s)
WIND_LIMIT_MPS = 100.0
#: a neighbour spacing beyond this (m) is no formation of small robots: the law is garbage
MAX_D1_M = 1000.0
#: math.exp overflows a float above this exponent
_EXP_MAX = 709.0

_FIELDS = ("schema", "a", "b", "c", "d", "source", "wind_min_mps", "wind_max_mps", "mse_m2", "meta")


def _number(field: str, v, what: str = "a finite number") -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(field, v, f"must be {what}, not {type(v).__name__}")
    try:
        f = float(v)
    except OverflowError:  # an integer too large for a float
        raise ConfigError(field, v, f"must be {what} (too large)") from None
    if not math.isfinite(f):
        raise ConfigError(field, v, f"must be {what}")
    return f


@dataclass(frozen=True)
class SpacingLaw:
    a: float
    b: float
    c: float
    d: float
    source: str = "eq9"
    # Wind range (m/s) over which the law was fitted; outside it the value is extrapolated.
    wind_min_mps: float = 0.1
    wind_max_mps: float = 15.0
    mse_m2: float | None = None
    meta: dict = field(default_factory=dict)

    def d1(self, wind_speed_mps):
        """Desired neighbour spacing D1 (m) for a wind speed U (m/s), or an array of speeds:
        eqs 9 and 14. One numpy expression for both, so a robot's D1 is the same bits whether
        its brain runs alone (the agent) or in a batch."""
        u = np.asarray(wind_speed_mps, dtype=float)
        if not np.all(np.isfinite(u)) or np.any(u < 0):
            raise ConfigError("wind_speed_mps", wind_speed_mps, "must be a finite number >= 0")
        with np.errstate(over="ignore", invalid="ignore"):
            term = 0.0 if self.a == 0 else self.a * np.exp(-self.b * u)
            d1 = term + self.c * u + self.d
        d1 = np.asarray(d1, dtype=float)
        if not np.all(np.isfinite(d1)):
            raise ConfigError("wind_speed_mps", wind_speed_mps,
                              f"the spacing law {self.source!r} overflows at this wind speed")
        return float(d1) if d1.ndim == 0 else d1

    def _value(self, u: float) -> float | None:
        """f(u), or None where it overflows or is not finite."""
        if self.a == 0:
            term = 0.0
        else:
            exponent = -self.b * u
            if exponent > _EXP_MAX or math.log(abs(self.a)) + exponent > _EXP_MAX:
                return None
            term = self.a * math.exp(exponent)
        value = term + self.c * u + self.d
        return value if math.isfinite(value) else None

    def range_m(self) -> tuple[float, float]:
        """(min, max) of D1 over the fitted wind range, sampled finely."""
        n = 400  # one array call: every agent checks its law at each reset (hundreds at once)
        vals = self.d1(self.wind_min_mps + (self.wind_max_mps - self.wind_min_mps) * np.arange(n) / (n - 1))
        return float(vals.min()), float(vals.max())

    def to_dict(self) -> dict:
        out = {"schema": LAW_SCHEMA}
        out.update(asdict(self))
        return out

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    def check(self, origin: str = "") -> "SpacingLaw":
        """Raise ConfigError unless D1 is finite and within (0, MAX_D1_M] m over the whole wind range.

        f is smooth, so 400 samples find its extremes; the exponential term is largest at one end
        of the range (its exponent is linear in U), so overflow is checked at both ends first.
        """
        pre = f"{origin}." if origin else ""
        where = f"the law's wind range [{self.wind_min_mps:g}, {self.wind_max_mps:g}] m/s"
        for u in (self.wind_min_mps, self.wind_max_mps):
            if self._value(u) is None:
                raise ConfigError(f"{pre}b", self.b, f"a*exp(-b*U) + c*U + d overflows at U = {u:g} m/s, inside {where}")
        n = 400
        us = [self.wind_min_mps + (self.wind_max_mps - self.wind_min_mps) * i / (n - 1) for i in range(n)]
        vals = [self._value(u) for u in us]
        if any(v is None for v in vals):
            u = us[vals.index(None)]
            raise ConfigError(f"{pre}b", self.b, f"a*exp(-b*U) + c*U + d overflows at U = {u:g} m/s, inside {where}")
        lo, hi = min(vals), max(vals)
        if lo <= 0:
            u = us[vals.index(lo)]
            raise ConfigError(f"{pre}D1", round(lo, 4), f"the law gives D1 <= 0 at U = {u:g} m/s, inside {where}")
        if hi > MAX_D1_M:
            u = us[vals.index(hi)]
            raise ConfigError(f"{pre}D1", float(f"{hi:.4g}"),
                              f"the law gives D1 above {MAX_D1_M:g} m at U = {u:g} m/s, inside {where}")
        return self

    @classmethod
    def from_dict(cls, data: dict, origin: str = "law") -> "SpacingLaw":
        """Validate a law mapping; a bad entry raises ConfigError naming `origin`.<field> and its value."""
        pre = f"{origin}." if origin else ""
        if not isinstance(data, dict):
            raise ConfigError(origin or "law", data, "a spacing law must be a JSON object")
        unknown = sorted(k for k in data if k not in _FIELDS)
        if unknown:
            raise ConfigError(f"{pre}{unknown[0]}", data[unknown[0]],
                              f"unknown field (a law has {', '.join(_FIELDS)})")
        schema = data.get("schema", LAW_SCHEMA)
        if schema != LAW_SCHEMA:
            raise ConfigError(f"{pre}schema", schema, f"expected {LAW_SCHEMA!r}")
        vals = {}
        for key in ("a", "b", "c", "d"):
            if key not in data:
                raise ConfigError(f"{pre}{key}", None, "missing coefficient")
            vals[key] = _number(f"{pre}{key}", data[key])
        w_min = _number(f"{pre}wind_min_mps", data.get("wind_min_mps", 0.1))
        w_max = _number(f"{pre}wind_max_mps", data.get("wind_max_mps", 15.0))
        if not 0 <= w_min < WIND_LIMIT_MPS:
            raise ConfigError(f"{pre}wind_min_mps", data.get("wind_min_mps"),
                              f"must be in [0, {WIND_LIMIT_MPS:g}) m/s")
        if not w_min < w_max <= WIND_LIMIT_MPS:
            raise ConfigError(f"{pre}wind_max_mps", data.get("wind_max_mps"),
                              f"must be above wind_min_mps ({w_min:g}) and at most {WIND_LIMIT_MPS:g} m/s")
        mse = data.get("mse_m2")
        if mse is not None:
            mse = _number(f"{pre}mse_m2", mse)
            if mse < 0:
                raise ConfigError(f"{pre}mse_m2", mse, "must be >= 0")
        source = data.get("source", origin or "law")
        if not isinstance(source, str) or len(source) > 200:
            raise ConfigError(f"{pre}source", source, "must be a string of at most 200 characters")
        meta = data.get("meta", {})
        if not isinstance(meta, dict):
            raise ConfigError(f"{pre}meta", meta, "must be a JSON object")
        law = cls(source=source, wind_min_mps=w_min, wind_max_mps=w_max, mse_m2=mse, meta=dict(meta), **vals)
        return law.check(origin)

    @classmethod
    def load(cls, path: str | Path, field: str = "law") -> "SpacingLaw":
        """Read a JSON law file. Every error is ONE ConfigError naming `field` (the config entry that
        names the file) and the path; the reason names the law's own field and value."""
        text = read_text(path, field, LAW_FILE_LIMIT)
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(field, str(path), f"not valid JSON ({exc.msg} at line {exc.lineno})") from None
        except ValueError as exc:  # e.g. an integer of more digits than Python converts
            raise ConfigError(field, str(path), f"not valid JSON ({exc})") from None
        try:
            return cls.from_dict(data, origin="")
        except ConfigError as exc:
            raise ConfigError(field, str(path), f"{exc.field}={exc.value!r}: {exc.reason}") from None


#: Eq 9 of the paper: the average over all four stability classes.
EQ9 = SpacingLaw(a=2.28, b=2.3, c=-0.03, d=0.52, source="eq9", mse_m2=7.3e-3)
#: Eq 8 of the paper: the E-F (inversion) fit only.
EQ8 = SpacingLaw(a=2.19, b=2.81, c=-0.03, d=0.53, source="eq8")


def resolve_law(spec: str | None, field: str = "law") -> SpacingLaw:
    """'eq9' (default), 'eq8', or a path to a JSON law file; errors name `field` (the config entry)."""
    if spec in (None, "", "eq9", "default"):
        return EQ9
    if spec == "eq8":
        return EQ8
    if not isinstance(spec, str):
        raise ConfigError(field, spec, "must be 'eq9', 'eq8' or the path of a JSON law file")
    return SpacingLaw.load(spec, field)
