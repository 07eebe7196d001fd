"""When a detection trial succeeds: the rules of section 4, read through the model of section 2.

After the formation is established at t_f, the robots sample their gas sensors through the window
[t_f, t_f + T] (T = the trial's time limit, one minute in the paper). Robot i takes n_i samples
and detects in k_i of them, so its detection rate is p_i = k_i / n_i: for a robot held still, the
probability P of eq 2 that it detects an odour patch (the simulated sensor is built so that it
does, docs/world.md). Three rules judge the same window:

* ``fused`` (eqs 3 and 6): the swarm's combined probability 1 - prod_i (1 - p_i) exceeds S_th.
  This is the rule the model optimises: eq 7 counts the sources for which it holds, and the
  spacing law (eq 9) is the spacing that makes that count largest.
* ``per-robot`` (eq 4, robot by robot): some robot's own rate exceeds S_th, max_i p_i > S_th.
  The union of single-sensor footprints: it grows with the spacing to a plateau and has no optimum.
* ``any-robot`` (the paper's words): some robot detected at least once in the window ("at least
  one robot could detect the odour plume in less than one minute after the formation was
  established"). With a sensor that detects at rate P, a point with P = 0.02 already gives a
  detection within a minute of 10 Hz samples almost surely: the rule's effective threshold is far
  below S_th, so it rewards reach, not coverage.

This module is the one implementation: both simulation engines (sim/trial.py TrialRecorder) and
the hardware supervisor (swarmd/supervisor/hardware.py) keep a `DetectionWindow` and ask it for
`decisions`; virtual-source scoring (sim/trial.py) and the report's model prediction
(swarmd/supervisor/report.py) call `decide_rates` on arrays of rates.
"""

from __future__ import annotations

import math

import numpy as np

from swarmd.errors import ConfigError
from swarmd.science.coverage import DEFAULT_S_TH
from swarmd.science.detection import combined_probability

#: the rules, in the order reports list them
RULES = ("fused", "per-robot", "any-robot")
#: the rule of the campaign specs before the model's rules existed (still read from old databases)
LEGACY_ANY = "any-robot-detects-within-limit"
_ALIASES = {LEGACY_ANY: "any-robot"}

RULE_DESCRIPTIONS = {
    "fused": "1 - prod(1 - p_i) > S_th (eqs 3, 6)",
    "per-robot": "max_i p_i > S_th (eq 4 per robot)",
    "any-robot": "a detection within the window (the paper's words)",
}


def check_rule(name, field: str = "trial.success") -> str:
    """The canonical name of a rule, or ConfigError naming the field and the value."""
    if isinstance(name, str):
        name = _ALIASES.get(name, name)
        if name in RULES:
            return name
    raise ConfigError(field, name, f"must be one of {', '.join(RULES)}")


def check_s_th(value, field: str = "trial.s_th") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and 0 < value < 1):
        raise ConfigError(field, value, "must be a probability threshold in (0, 1)")
    return float(value)


def fused_probability(rates, axis: int = -1):
    """Eq 3 over the robots: 1 - prod_i (1 - p_i) (swarmd.science.detection)."""
    return combined_probability(np.clip(np.asarray(rates, dtype=float), 0.0, 1.0), axis=axis)


def decide_rates(rule: str, rates, any_detection=None, s_th: float = DEFAULT_S_TH, axis: int = -1):
    """The rule applied to detection rates (robots along `axis`; any leading shape, e.g. one row
    per virtual source). `any_detection` (same leading shape) is needed for "any-robot" only;
    without it "any-robot" is decided from the rates (some rate > 0)."""
    rule = check_rule(rule, "rule")
    p = np.asarray(rates, dtype=float)
    if rule == "fused":
        return fused_probability(p, axis) > s_th
    if rule == "per-robot":
        return np.max(p, axis=axis) > s_th if p.shape[axis] else np.zeros(np.delete(p.shape, axis), dtype=bool)
    if any_detection is not None:
        return np.asarray(any_detection, dtype=bool)
    return np.any(p > 0, axis=axis)


class DetectionWindow:
    """Per-robot detection counts over the window after the formation is established.

        win = DetectionWindow(n_robots=3, time_limit_s=60)
        win.open(t_f)                        # when the formation is established
        win.add(t, detections)               # every sample (all robots), or add_one(i, t, det)
        win.decisions(s_th)                  # {"fused": ..., "per-robot": ..., "any-robot": ...}

    Samples before `open` or after t_f + time_limit_s are not counted. A robot with no sample in
    the window has no rate (it counts as p_i = 0).
    """

    def __init__(self, n_robots: int, time_limit_s: float):
        self.n = int(n_robots)
        self.time_limit_s = float(time_limit_s)
        self.opened_at: float | None = None
        self.samples = np.zeros(self.n, dtype=np.int64)
        self.detections = np.zeros(self.n, dtype=np.int64)
        self.first: tuple[float, int] | None = None  # (t, robot index) of the first detection in the window
        self.last_t: float | None = None

    def open(self, t: float) -> None:
        if self.opened_at is None:
            self.opened_at = float(t)

    def inside(self, t: float) -> bool:
        return self.opened_at is not None and self.opened_at <= t <= self.opened_at + self.time_limit_s + 1e-9

    def add(self, t: float, detections, present=None) -> None:
        """One sample of every robot at time t (detections (N,) bool; present (N,) bool: robots
        that reported)."""
        if not self.inside(t):
            return
        det = np.asarray(detections, dtype=bool).reshape(self.n)
        here = np.ones(self.n, dtype=bool) if present is None else np.asarray(present, dtype=bool).reshape(self.n)
        self.samples += here
        hit = det & here
        self.detections += hit
        if self.first is None and hit.any():
            self.first = (float(t), int(np.argmax(hit)))
        self.last_t = float(t)

    def add_one(self, i: int, t: float, detection: bool) -> None:
        """One sample of robot i (the hardware supervisor gets robots' states one at a time)."""
        if not self.inside(t):
            return
        self.samples[i] += 1
        if detection:
            self.detections[i] += 1
            if self.first is None:
                self.first = (float(t), int(i))
        self.last_t = float(t)

    @property
    def rates(self) -> np.ndarray:
        return np.where(self.samples > 0, self.detections / np.maximum(self.samples, 1), 0.0)

    @property
    def any_detection(self) -> bool:
        return bool(self.detections.sum() > 0)

    def complete(self, t: float) -> bool:
        """Has the window run to its end by time t?"""
        return self.opened_at is not None and t >= self.opened_at + self.time_limit_s - 1e-9

    def decisions(self, s_th: float = DEFAULT_S_TH) -> dict[str, bool]:
        """Every rule's verdict on the window (False for all while no window was opened)."""
        if self.opened_at is None:
            return {r: False for r in RULES}
        p = self.rates
        return {r: bool(decide_rates(r, p, self.any_detection, s_th)) for r in RULES}

    def summary(self, s_th: float = DEFAULT_S_TH) -> dict:
        """What a trial's outcome stores about its window."""
        return {
            "opened_at_s": self.opened_at,
            "time_limit_s": self.time_limit_s,
            "s_th": float(s_th),
            "samples": self.samples.tolist(),
            "detections": self.detections.tolist(),
            "rates": [float(x) for x in self.rates],
            "fused_probability": float(fused_probability(self.rates)) if self.n else 0.0,
            "rules": self.decisions(s_th),
        }


def decide_any(established_at: float | None, detection_times, time_limit_s: float) -> bool:
    """The "any-robot" rule from a list of detection times: one in [t_f, t_f + time_limit_s]."""
    if established_at is None:
        return False
    return any(established_at <= t <= established_at + time_limit_s for t in detection_times)
