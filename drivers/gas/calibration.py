"""Gas sensor calibration: clean-air R0 per channel, saved as JSON ("swarmd.gas-calibration/1").

`swarm gas-calibrate --gas PORT` records Rs in clean air for a while (after warm-up) and keeps
the median per channel; the spread (relative median absolute deviation) tells whether the
sensor had settled. Drivers load the file via `[driver.gas] calibration = "path.json"`.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from swarmd.errors import ConfigError
from swarmd.files import KIB, read_text

SCHEMA = "swarmd.gas-calibration/1"
#: a calibration is a few hundred bytes per channel
CALIBRATION_FILE_LIMIT = 256 * KIB
MAX_SPREAD = 0.05  # relative MAD above which the sensor is reported as not settled


def clean_air_r0(rs_samples) -> tuple[np.ndarray, np.ndarray]:
    """(T, N) Rs samples -> (R0 median per channel, relative MAD per channel). inf samples ignored."""
    rs = np.asarray(rs_samples, dtype=float)
    if rs.ndim != 2 or rs.shape[0] == 0:
        raise ConfigError("calibration.samples", rs.shape, "need a (T, N) array with T >= 1")
    rs = np.where(np.isfinite(rs), rs, np.nan)
    if np.isnan(rs).all(axis=0).any():
        bad = int(np.flatnonzero(np.isnan(rs).all(axis=0))[0])
        raise ConfigError("calibration.channel", bad, "no valid reading (open or shorted sensor?)")
    r0 = np.nanmedian(rs, axis=0)
    spread = np.nanmedian(np.abs(rs - r0), axis=0) / r0
    return r0, spread


def exponent_from_point(ratio: float, c: float, c_scale: float) -> float:
    """The slope b of Rs/R0 = (1 + c/c_scale)^-b through one known concentration."""
    if not 0 < ratio < 1:
        raise ConfigError("calibration.ratio", ratio, "Rs/R0 at a known gas level must be in (0, 1)")
    if not c > 0 or not c_scale > 0:
        raise ConfigError("calibration.concentration", c, "must be > 0")
    return float(-np.log(ratio) / np.log1p(c / c_scale))


def build(names, models, r0, spread, samples: int) -> dict:
    return {
        "schema": SCHEMA,
        "created_unix": time.time(),
        "samples": int(samples),
        "channels": [
            {"name": n, "model": m, "r0_ohm": float(r), "spread": float(s), "settled": bool(s <= MAX_SPREAD)}
            for n, m, r, s in zip(names, models, r0, spread)
        ],
    }


def save(path: str | Path, doc: dict) -> None:
    Path(path).write_text(json.dumps(doc, indent=2) + "\n")


def _positive_finite(v) -> bool:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        f = float(v)
    except OverflowError:  # an integer too large for a float
        return False
    return math.isfinite(f) and f > 0


def load(path: str | Path, field: str = "driver.gas.calibration") -> dict[str, float]:
    """channel name -> R0 (ohm)."""
    text = read_text(path, field, CALIBRATION_FILE_LIMIT)
    try:
        doc = json.loads(text)
    except ValueError as exc:  # JSONDecodeError, or an integer of too many digits
        raise ConfigError(field, str(path), f"not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise ConfigError(field, str(path), f"not a {SCHEMA} document")
    channels = doc.get("channels", [])
    if not isinstance(channels, list):
        raise ConfigError(f"{field}.channels", channels, "must be a list")
    out = {}
    for i, ch in enumerate(channels):
        if not isinstance(ch, dict) or not isinstance(ch.get("name"), str) or "r0_ohm" not in ch:
            raise ConfigError(f"{field}.channels[{i}]", ch, "needs name and r0_ohm")
        r0 = ch["r0_ohm"]
        if not _positive_finite(r0):
            raise ConfigError(f"{field}.channels[{i}].r0_ohm", r0, "must be a finite number > 0 (ohm)")
        out[ch["name"]] = float(r0)
    return out
