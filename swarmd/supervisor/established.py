"""When is a formation "established", and did a trial succeed?

The definition (docs/experiments.md); it is the same rule the simulator's launcher applies, so a
real-robot campaign and a simulated one count alike. With the metrics of
swarmd.control.formation_error, checked twice a second:

* line: along-wind spread <= ``spread_max_d1`` x D1 AND every neighbour gap within
  ``gap_max_rel_error`` x D1 of D1 (gap_max_rel_error <= 0.3 by default);
* hyperball: every robot's nearest neighbour within ``nn_max_rel_error`` x D1 of D1;
* the condition holds without a break for ``hold_s`` seconds; the formation time is the moment
  the hold completes. Not established within ``max_formation_s``: established = False, a failure.

A split swarm (two lines, a straggler) has a large gap, so it never counts as one line.

Success ("any-robot-detects-within-limit"): the formation is established at t_f, and some robot
reports a detection at a time t with t_f <= t <= t_f + time_limit_s.
"""

from __future__ import annotations

import numpy as np

from swarmd.control.formation import formation_error

DEFAULTS = {"gap_max_rel_error": 0.3, "spread_max_d1": 0.5, "nn_max_rel_error": 0.3, "hold_s": 2.0}


def formation_ok(positions, wind_dir, d1_m: float, formation: str, gap_max_rel_error: float = 0.3,
                 spread_max_d1: float = 0.5, nn_max_rel_error: float = 0.3) -> tuple[bool, dict]:
    """Is the formation condition met right now? Returns (ok, metrics)."""
    pos = np.asarray(positions, dtype=float)
    m = formation_error(pos, wind_dir, d1_m)
    if len(pos) < 2:
        return True, m
    if formation == "hyperball":
        dist = np.linalg.norm(pos[:, None] - pos[None, :], axis=-1)
        np.fill_diagonal(dist, np.inf)
        nn_err = np.abs(dist.min(axis=1) - d1_m) / d1_m
        m["nn_max_rel_error"] = float(nn_err.max())
        return bool(np.all(nn_err <= nn_max_rel_error)), m
    ok = m["along_wind_spread_m"] <= spread_max_d1 * d1_m and m["gap_max_rel_error"] <= gap_max_rel_error
    return bool(ok), m


class EstablishmentDetector:
    """Feed it (t, positions) samples in time order; `established_at` is set once the condition
    has held for hold_s seconds (to the time the hold completed)."""

    def __init__(self, formation: str, d1_m: float, wind_dir, gap_max_rel_error: float = 0.3,
                 spread_max_d1: float = 0.5, nn_max_rel_error: float = 0.3, hold_s: float = 2.0):
        self.formation = formation
        self.d1_m = float(d1_m)
        self.wind_dir = np.asarray(wind_dir, dtype=float)
        self.limits = (gap_max_rel_error, spread_max_d1, nn_max_rel_error)
        self.hold_s = float(hold_s)
        self._since: float | None = None
        self.established_at: float | None = None
        self.last_metrics: dict | None = None

    def update(self, t: float, positions) -> float | None:
        if self.established_at is not None:
            return self.established_at
        ok, self.last_metrics = formation_ok(positions, self.wind_dir, self.d1_m, self.formation, *self.limits)
        if not ok:
            self._since = None
            return None
        if self._since is None:
            self._since = float(t)
        if float(t) - self._since >= self.hold_s:
            self.established_at = float(t)
        return self.established_at


def decide_success(established_at: float | None, detection_times, time_limit_s: float) -> bool:
    """The rule "any-robot-detects-within-limit": a detection in [t_f, t_f + time_limit_s]."""
    if established_at is None:
        return False
    return any(established_at <= t <= established_at + time_limit_s for t in detection_times)
