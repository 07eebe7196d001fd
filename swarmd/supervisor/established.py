"""When is a formation "established", and did a trial succeed?

The definition (docs/experiments.md), with the metrics of swarmd.control.formation_error:

* line: the along-wind spread of the swarm is at most ``spread_max_d1`` x D1 AND the mean
  relative gap error (mean_k |g_k - D1| / D1) is at most ``gap_rel_error_max``;
* hyperball: the mean relative error of every robot's nearest-neighbour distance against D1 is at
  most ``gap_rel_error_max`` (a hyperball is no line, so the spread test does not apply);
* in both cases the swarm is one group (no robot farther than 2 D1 from the rest), and the
  condition holds without a break for ``hold_s`` seconds. The formation time is the start of that
  unbroken stretch. Not established within ``max_formation_s``: established = False, a failure.

Success ("any-robot-detects-within-limit"): established, and the first detection of any robot
comes no later than ``time_limit_s`` after the formation time (a robot that already detects while
the swarm is still forming counts: it found the plume before the clock even started).
"""

from __future__ import annotations

import numpy as np

from swarmd.control.formation import formation_error


def hyperball_error(positions, d1_m: float) -> float:
    """Mean over robots of |nearest-neighbour distance - D1| / D1."""
    pos = np.asarray(positions, dtype=float)
    if len(pos) < 2:
        return 0.0
    dist = np.linalg.norm(pos[:, None] - pos[None, :], axis=-1)
    np.fill_diagonal(dist, np.inf)
    return float(np.mean(np.abs(dist.min(axis=1) - d1_m) / d1_m))


def formation_ok(positions, wind_dir, d1_m: float, formation: str, gap_rel_error_max: float,
                 spread_max_d1: float) -> tuple[bool, dict]:
    """Is the formation condition met right now? Returns (ok, metrics)."""
    m = formation_error(positions, wind_dir, d1_m, link_m=2.0 * d1_m)
    one_group = m["n_groups"] <= 1
    if formation == "hyperball":
        m["nn_rel_error"] = hyperball_error(positions, d1_m)
        ok = one_group and m["nn_rel_error"] <= gap_rel_error_max
    else:
        ok = one_group and m["gap_rel_error"] <= gap_rel_error_max and m["along_wind_spread_m"] <= spread_max_d1 * d1_m
    return bool(ok), m


class EstablishmentDetector:
    """Feed it (t, positions) samples in time order; it reports the formation time once the
    condition has held for hold_s seconds."""

    def __init__(self, formation: str, d1_m: float, wind_dir, gap_rel_error_max: float = 0.2,
                 spread_max_d1: float = 0.5, hold_s: float = 2.0):
        self.formation = formation
        self.d1_m = float(d1_m)
        self.wind_dir = np.asarray(wind_dir, dtype=float)
        self.gap_rel_error_max = gap_rel_error_max
        self.spread_max_d1 = spread_max_d1
        self.hold_s = hold_s
        self._since: float | None = None
        self.established_at: float | None = None
        self.last_metrics: dict | None = None

    def update(self, t: float, positions) -> float | None:
        if self.established_at is not None:
            return self.established_at
        ok, self.last_metrics = formation_ok(positions, self.wind_dir, self.d1_m, self.formation,
                                             self.gap_rel_error_max, self.spread_max_d1)
        if not ok:
            self._since = None
            return None
        if self._since is None:
            self._since = float(t)
        if float(t) - self._since >= self.hold_s:
            self.established_at = self._since
        return self.established_at


def decide_success(established: bool, time_to_formation_s: float | None, first_detection_s: float | None,
                   time_limit_s: float) -> bool:
    """The success rule "any-robot-detects-within-limit" (times in s since the trial start)."""
    if not established or time_to_formation_s is None or first_detection_s is None:
        return False
    return first_detection_s <= time_to_formation_s + time_limit_s
