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

LAW_SCHEMA = "swarmd.spacing-law/1"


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
        d1 = self.a * np.exp(-self.b * u) + self.c * u + self.d
        return float(d1) if d1.ndim == 0 else d1

    def range_m(self) -> tuple[float, float]:
        """(min, max) of D1 over the fitted wind range, sampled finely."""
        n = 400
        vals = [
            self.d1(self.wind_min_mps + (self.wind_max_mps - self.wind_min_mps) * i / (n - 1))
            for i in range(n)
        ]
        return min(vals), max(vals)

    def to_dict(self) -> dict:
        out = {"schema": LAW_SCHEMA}
        out.update(asdict(self))
        return out

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def from_dict(cls, data: dict, origin: str = "law") -> "SpacingLaw":
        if not isinstance(data, dict):
            raise ConfigError(origin, data, "a spacing law must be a JSON object")
        schema = data.get("schema", LAW_SCHEMA)
        if schema != LAW_SCHEMA:
            raise ConfigError(f"{origin}.schema", schema, f"expected {LAW_SCHEMA!r}")
        vals = {}
        for key in ("a", "b", "c", "d"):
            if key not in data:
                raise ConfigError(f"{origin}.{key}", None, "missing coefficient")
            v = data[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"{origin}.{key}", v, "must be a finite number")
            vals[key] = float(v)
        law = cls(
            source=str(data.get("source", origin)),
            wind_min_mps=float(data.get("wind_min_mps", 0.1)),
            wind_max_mps=float(data.get("wind_max_mps", 15.0)),
            mse_m2=data.get("mse_m2"),
            meta=dict(data.get("meta", {})),
            **vals,
        )
        lo, _ = law.range_m()
        if lo <= 0:
            raise ConfigError(origin, data, f"the law gives D1 <= 0 ({lo:.3f} m) inside its wind range")
        return law

    @classmethod
    def load(cls, path: str | Path) -> "SpacingLaw":
        p = Path(path)
        try:
            data = json.loads(p.read_text())
        except FileNotFoundError:
            raise ConfigError("law", str(path), "file not found") from None
        except json.JSONDecodeError as exc:
            raise ConfigError("law", str(path), f"not valid JSON ({exc.msg} at line {exc.lineno})") from None
        return cls.from_dict(data, origin=str(path))


#: Eq 9 of the paper: the average over all four stability classes.
EQ9 = SpacingLaw(a=2.28, b=2.3, c=-0.03, d=0.52, source="eq9", mse_m2=7.3e-3)
#: Eq 8 of the paper: the E-F (inversion) fit only.
EQ8 = SpacingLaw(a=2.19, b=2.81, c=-0.03, d=0.53, source="eq8")


def resolve_law(spec: str | None) -> SpacingLaw:
    """'eq9' (default), 'eq8', or a path to a JSON law file."""
    if spec in (None, "", "eq9", "default"):
        return EQ9
    if spec == "eq8":
        return EQ8
    return SpacingLaw.load(spec)
