"""Formations as plug-ins: one table, one entry per formation.

A formation is what the robot-to-robot part of the brain pulls the swarm into. Each entry of
`FORMATIONS` names:

* `pair_forces(p_ij, u, d1, d2, dd, params)`: the force of each neighbour on its robot, edge by
  edge (offsets p_ij (E, 2), the robot's unit wind u (E, 2) and its distances (E,)). The brain
  sums them per robot (eq 15);
* `metric(positions, wind_dir, d1)`: the formation's own equilibrium metric, a dict whose
  "error" is 0 at the ideal formation (for plots and reports);
* `holds(metrics, d1, limits)`: is the formation in place right now? Held for `limits.hold_s`
  it counts as established (`EstablishmentDetector`).

Adding a formation is adding one module-level entry here (or `register()` from elsewhere): the
parameter validator, the CLI choices, the campaign spec and the reports read this table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from swarmd.control.hyperball import hyperball_pair_forces
from swarmd.control.lineup import lineup_pair_forces
from swarmd.control.metrics import formation_error, nearest_neighbour_metrics
from swarmd.errors import ConfigError


@dataclass(frozen=True)
class EstablishLimits:
    """When a formation counts as established (docs/experiments.md)."""

    #: line: every neighbour gap within this fraction of D1
    gap_max_rel_error: float = 0.3
    #: line: along-wind spread at most this many D1
    spread_max_d1: float = 0.5
    #: hyperball: every robot's nearest neighbour within this fraction of D1
    nn_max_rel_error: float = 0.3
    #: the condition must hold without a break this long (s)
    hold_s: float = 2.0

    @classmethod
    def from_mapping(cls, data: dict | None) -> "EstablishLimits":
        return cls(**{k: float(v) for k, v in (data or {}).items()})


@dataclass(frozen=True)
class Formation:
    name: str
    description: str
    pair_forces: Callable[..., np.ndarray]
    metric: Callable[..., dict]
    holds: Callable[[dict, float, EstablishLimits], bool]
    #: axis label of the metric's "error" in plots
    metric_label: str


# ---------------------------------------------------------------------------- the line


def _line_pair_forces(p_ij, u, d1, d2, dd, params) -> np.ndarray:
    """Eqs 12-13 edge by edge; eq 13's along-wind reach is Delta_d or D2 (params.x_reach)."""
    x_reach = dd if params.x_reach == "delta_d" else d2
    f = lineup_pair_forces(p_ij[:, None, :], u, d1, d2, params.mu1, params.mu2, params.mu3,
                           params.softening_factor, None, x_reach)
    return f[:, 0, :]


def _line_holds(m: dict, d1: float, limits: EstablishLimits) -> bool:
    if m["n_robots"] < 2:
        return True
    return bool(m["along_wind_spread_m"] <= limits.spread_max_d1 * d1
                and m["gap_max_rel_error"] <= limits.gap_max_rel_error)


# ---------------------------------------------------------------------------- the hyperball


def _hyperball_pair_forces(p_ij, u, d1, d2, dd, params) -> np.ndarray:
    """Gazi & Passino's attraction reaches the whole neighbourhood (Delta_d), not just D2."""
    f = hyperball_pair_forces(p_ij[:, None, :], d1, dd, params.mu1, params.mu2, params.softening_factor, None)
    return f[:, 0, :]


def _hyperball_metric(positions, wind_dir, d1) -> dict:
    m = nearest_neighbour_metrics(positions, d1)
    m["error"] = m["nn_rel_error"]
    return m


def _hyperball_holds(m: dict, d1: float, limits: EstablishLimits) -> bool:
    if m["n_robots"] < 2:
        return True
    return bool(m["nn_max_rel_error"] <= limits.nn_max_rel_error)


FORMATIONS: dict[str, Formation] = {}


def register(formation: Formation) -> None:
    FORMATIONS[formation.name] = formation


register(Formation(
    "line", "the paper's wind-biased cross-wind line (eqs 10-15)",
    _line_pair_forces, formation_error, _line_holds,
    "formation error (along-wind spread / D1 + mean gap error)",
))
register(Formation(
    "hyperball", "the isotropic baseline of section 4.1.4 (Gazi & Passino 2004)",
    _hyperball_pair_forces, _hyperball_metric, _hyperball_holds,
    "nearest-neighbour error (mean |nn - D1| / D1)",
))


def names() -> tuple[str, ...]:
    return tuple(FORMATIONS)


def get(name: str, field: str = "formation") -> Formation:
    try:
        return FORMATIONS[name]
    except (KeyError, TypeError):
        raise ConfigError(field, name, f"must be one of {', '.join(names())}") from None


# ---------------------------------------------------------------------------- established


def formation_holds(positions, wind_dir, d1_m: float, formation: str,
                    limits: EstablishLimits = EstablishLimits()) -> tuple[bool, dict]:
    """Is the formation in place right now? Returns (ok, its metrics)."""
    f = get(formation)
    m = f.metric(np.asarray(positions, dtype=float), wind_dir, d1_m)
    return f.holds(m, float(d1_m), limits), m


class EstablishmentDetector:
    """The one "established" rule (sim engines and the hardware supervisor): feed it
    (t, positions) samples in time order; `established_at` is set once the formation's condition
    has held for limits.hold_s seconds (to the time the hold completed)."""

    def __init__(self, formation: str, d1_m: float, wind_dir, limits: EstablishLimits = EstablishLimits()):
        self.formation = get(formation).name
        self.d1_m = float(d1_m)
        self.wind_dir = np.asarray(wind_dir, dtype=float)
        self.limits = limits
        self._since: float | None = None
        self.established_at: float | None = None
        self.last_metrics: dict | None = None

    def update(self, t: float, positions) -> float | None:
        ok, self.last_metrics = formation_holds(positions, self.wind_dir, self.d1_m, self.formation, self.limits)
        if self.established_at is not None:
            return self.established_at
        if not ok:
            self._since = None
            return None
        if self._since is None:
            self._since = float(t)
        if float(t) - self._since >= self.limits.hold_s:
            self.established_at = float(t)
        return self.established_at


def decide_success(established_at: float | None, detection_times, time_limit_s: float) -> bool:
    """The rule "any-robot-detects-within-limit": a detection in [t_f, t_f + time_limit_s]."""
    if established_at is None:
        return False
    return any(established_at <= t <= established_at + time_limit_s for t in detection_times)
