"""Baseline tracking and detection with hysteresis (docs/hardware.md, section "gas").

Per channel: skip a warm-up window, then follow the clean-air resistance Rbase with an EMA of
time constant tau (updated only while no detection is active, so a plume is never learned into
the baseline). Detection rises when Rs/Rbase < 1 - drop for `confirm` samples in a row and clears
when Rs/Rbase > 1 - drop/2. The response reported to the agent is g - 1 with g = Rbase/Rs, the
conductance ratio: 0 in clean air, growing with concentration.
"""

from __future__ import annotations

import math

import numpy as np

from swarmd.errors import ConfigError


class GasDetector:
    def __init__(self, channels: int, drop: float = 0.25, confirm: int = 3, tau_s: float = 300.0,
                 warmup_s: float = 0.0, r0_ohm=None):
        if not 0 < drop < 1:
            raise ConfigError("driver.gas.drop", drop, "must be in (0, 1)")
        if not isinstance(confirm, int) or confirm < 1:
            raise ConfigError("driver.gas.confirm", confirm, "must be an integer >= 1")
        if not tau_s > 0:
            raise ConfigError("driver.gas.baseline_tau_s", tau_s, "must be > 0")
        self.n = channels
        self.drop = drop
        self.confirm = confirm
        self.tau = tau_s
        self.warmup = warmup_s
        self.baseline = (np.full(channels, np.nan) if r0_ohm is None
                         else np.asarray(r0_ohm, dtype=float).copy())
        self.active = np.zeros(channels, dtype=bool)
        self._run = np.zeros(channels, dtype=int)
        self._t0: float | None = None
        self._t_last: float | None = None

    @property
    def detected(self) -> bool:
        return bool(self.active.any())

    def warming_up(self, t: float) -> bool:
        return self._t0 is None or t - self._t0 < self.warmup

    def update(self, t: float, rs_ohm) -> np.ndarray:
        """Feed one sample set at time t (s); returns the per-channel response g - 1."""
        rs = np.asarray(rs_ohm, dtype=float)
        if self._t0 is None:
            self._t0 = t
        dt = 0.0 if self._t_last is None else max(t - self._t_last, 0.0)
        self._t_last = t
        valid = np.isfinite(rs) & (rs > 0)
        if self.warming_up(t):
            return np.zeros(self.n)
        fresh = valid & np.isnan(self.baseline)
        self.baseline[fresh] = rs[fresh]
        ratio = np.where(valid, rs / np.where(np.isnan(self.baseline), 1.0, self.baseline), 1.0)
        below = ratio < 1.0 - self.drop
        self._run = np.where(below, self._run + 1, 0)
        rise = self._run >= self.confirm
        clear = ratio > 1.0 - self.drop / 2.0
        self.active = np.where(self.active, ~clear, rise)
        # EMA baseline, frozen during a detection (and for samples that dip below the threshold).
        alpha = 1.0 - math.exp(-dt / self.tau) if dt > 0 else 0.0
        learn = valid & ~self.active & ~below
        self.baseline = np.where(learn, self.baseline + alpha * (rs - self.baseline), self.baseline)
        with np.errstate(divide="ignore"):
            return np.where(valid, self.baseline / rs - 1.0, 0.0)
