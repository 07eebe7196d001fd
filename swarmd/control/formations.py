"""Formations as plug-ins: one table, one entry per formation.

A formation is what the robot-to-robot part of the brain pulls the swarm into. Each entry of
`FORMATIONS` names:

* `pair_forces(p_ij, u, d1, d2, dd, params)`: the force of each neighbour on its robot, edge by
  edge (offsets p_ij (E, 2), the robot's unit wind u (E, 2) and its distances (E,)). The brain
  sums them per robot (eq 15). A formation with `per_robot` also gets `owner=` and `mask=`
  (each edge's robot, and the edges within Delta_d), to read a robot's whole neighbourhood;
* `metric(positions, wind_dir, d1)`: the formation's own equilibrium metric, a dict whose
  "error" is 0 at the ideal formation (for plots and reports);
* `holds(metrics, d1, limits)`: is the formation in place right now (its own shape test)?
* `layout(n, d1)`: its ideal layout, wind frame (along, across), for the coverage model's
  prediction beside a measured rate (swarmd/supervisor/expect.py), or None: where the
  formation's own forces settle the robots (the hyperball);
* `range_d1(n)`: the neighbourhood (Delta_d) n robots need, in units of D1, if more than the default;
* `per_robot`: its pair forces read each robot's whole neighbourhood (below).

"Established" (`EstablishmentDetector`) is one of two rules, the same for every formation
(`EstablishLimits.rule`):

* ``shape``: the formation's own `holds` test has held for `limits.hold_s`;
* ``settled``: the swarm is one group (the metric's ``n_groups``, each formation linking robots at
  its own neighbour distance) and has stopped moving: for `limits.hold_s` no robot moved more than
  `settle_mps` x hold_s from where it stood when the hold began (turning on the spot is not
  moving: a jammed robot may spin). It asks nothing about the shape, so it is fair to a formation
  whose equilibrium is not the target spacing (the hyperball settles at 0.7-0.8 D1 and fails the
  shape test's 30 %).

Adding a formation is adding one module-level entry here (or `register()` from elsewhere): the
parameter validator, the CLI choices, the campaign spec and the reports read this table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from swarmd.control import staggered
from swarmd.control.hyperball import hyperball_pair_forces
from swarmd.control.lineup import lineup_pair_forces
from swarmd.control.metrics import count_groups, formation_error, nearest_neighbour_metrics
from swarmd.errors import ConfigError

ESTABLISH_RULES = ("shape", "settled")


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
    #: "shape" (the formation's own test) or "settled" (one group, no robot moving)
    rule: str = "shape"
    #: settled: no robot moved more than this speed x hold_s during the hold (m/s)
    settle_mps: float = 0.02

    @classmethod
    def from_mapping(cls, data: dict | None) -> "EstablishLimits":
        data = dict(data or {})
        rule = data.pop("rule", "shape")
        if rule not in ESTABLISH_RULES:
            raise ConfigError("established.rule", rule, f"must be one of {', '.join(ESTABLISH_RULES)}")
        return cls(rule=rule, **{k: float(v) for k, v in data.items()})


@dataclass(frozen=True)
class Formation:
    name: str
    description: str
    pair_forces: Callable[..., np.ndarray]
    metric: Callable[..., dict]
    holds: Callable[[dict, float, EstablishLimits], bool]
    #: axis label of the metric's "error" in plots
    metric_label: str
    #: the ideal layout of n robots at spacing d1, wind frame (along, across) (n, 2); None: where
    #: the formation's own forces settle them (swarmd.supervisor.expect relaxes them)
    layout: Callable[[int, float], np.ndarray] | None
    #: the neighbourhood range n robots need, in D1 (None: the controller's default suffices)
    range_d1: Callable[[int], float] | None = None
    #: pair_forces also takes owner= (E,) and mask= (E,): each robot's edges, to read its neighbourhood
    per_robot: bool = False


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


def _line_layout(n: int, d1: float) -> np.ndarray:
    """N robots on a cross-wind line, D1 apart, centred."""
    return np.column_stack([np.zeros(int(n)), (np.arange(int(n)) - (n - 1) / 2.0) * d1])


def _hyperball_metric(positions, wind_dir, d1) -> dict:
    m = nearest_neighbour_metrics(positions, d1)
    m["error"] = m["nn_rel_error"]
    m["n_groups"] = count_groups(positions, 2.0 * d1) if len(positions) else 0
    return m


def _staggered_pair_forces(p_ij, u, d1, d2, dd, params, owner=None, mask=None) -> np.ndarray:
    return staggered.staggered_pair_forces(p_ij, u, d1, params.d2_factor, params.mu1, params.mu2, params.mu3,
                                           params.softening_factor, owner, mask)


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
    "formation error (along-wind spread / D1 + mean gap error)", _line_layout,
))
register(Formation(
    "hyperball", "the isotropic baseline of section 4.1.4 (Gazi & Passino 2004)",
    _hyperball_pair_forces, _hyperball_metric, _hyperball_holds,
    "nearest-neighbour error (mean |nn - D1| / D1)", None,
))
register(Formation(
    "staggered", "two cross-wind rows, D1/2 apart across and 5 D1 along the wind (the model's free layout)",
    _staggered_pair_forces, staggered.staggered_metric, staggered.staggered_holds,
    "staggered-rows error (gap error + along-wind step error)", staggered.staggered_layout,
    staggered.range_d1, per_robot=True,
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
    (t, positions) samples in time order, positions (N, 2) (or poses (N, 3): the heading is not
    used); `established_at` is set once the rule's condition has held for limits.hold_s seconds
    (to the time the hold completed)."""

    def __init__(self, formation: str, d1_m: float, wind_dir, limits: EstablishLimits = EstablishLimits()):
        self.formation = get(formation).name
        self.d1_m = float(d1_m)
        self.wind_dir = np.asarray(wind_dir, dtype=float)
        self.limits = limits
        self._since: float | None = None
        self._anchor: np.ndarray | None = None
        self.established_at: float | None = None
        self.last_metrics: dict | None = None

    def _settled(self, t: float, poses: np.ndarray, m: dict) -> float | None:
        """One group, and no robot farther than settle_mps x hold_s from where it stood when the
        hold began; a robot that moves farther starts the hold again from there."""
        lim = self.limits
        if m.get("n_groups", 1) != 1:
            self._anchor, self._since = None, None
            return None
        anchor = self._anchor
        moved = (float(np.hypot(*(poses - anchor).T).max()) if anchor is not None and anchor.shape == poses.shape
                 and len(poses) else math.inf)
        if moved > lim.settle_mps * lim.hold_s:
            self._anchor, self._since = poses.copy(), t
        elif t - self._since >= lim.hold_s:
            self.established_at = t
        return self.established_at

    def update(self, t: float, positions) -> float | None:
        poses = np.asarray(positions, dtype=float)
        poses = poses.reshape(-1, poses.shape[-1] if poses.ndim else 2)[:, :2]
        shape_ok, self.last_metrics = formation_holds(poses[:, :2], self.wind_dir, self.d1_m, self.formation,
                                                      self.limits)
        if self.established_at is not None:
            return self.established_at
        if self.limits.rule == "settled":
            return self._settled(float(t), poses, self.last_metrics)
        if not shape_ok:
            self._since = None
            return None
        if self._since is None:
            self._since = float(t)
        if float(t) - self._since >= self.limits.hold_s:
            self.established_at = float(t)
        return self.established_at
