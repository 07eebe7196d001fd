"""A plume given as frames in a file: a time series of 2-D concentration grids (and optionally
wind grids), as the paper fed ANSYS Fluent output at 10 cm height to its robots.

File layout (`.npz`, see docs/world.md):
    t              (T,)         frame times, s, strictly increasing (T >= 1)
    x              (nx,)        cell-centre x coordinates, m, strictly increasing (nx >= 2)
    y              (ny,)        cell-centre y coordinates, m, strictly increasing (ny >= 2)
    concentration  (T, ny, nx)  g/m^3, finite, >= 0
    wind_u, wind_v (T, ny, nx)  optional, both or neither: air velocity, m/s, finite
    source_xy      (2,)         optional: the source position, m
Space: bilinear between grid points; outside the grid the concentration is 0 and the wind is
that of the nearest edge. Time: world time t is read at frame time t[0] + t; between frames
either linear interpolation or hold-the-previous-frame; past t[-1] either loop (period
t[-1] - t[0], so the last frame should equal the first for a seamless loop) or clamp to the
last frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.plumes.base import Plume
from swarmd.errors import ConfigError
from swarmd.files import MIB, check_file

#: a frames file of a long CFD run: 512 MiB compressed
FRAMES_FILE_LIMIT = 512 * MIB

_KNOWN = {"t", "x", "y", "concentration", "wind_u", "wind_v", "source_xy"}


def write_frames(path: str | Path, t, x, y, concentration, wind_u=None, wind_v=None,
                 source_xy=None) -> Path:
    """Write a frames file; the result is checked with the same rules `load_frames` applies."""
    arrays = {"t": np.asarray(t, float), "x": np.asarray(x, float), "y": np.asarray(y, float),
              "concentration": np.asarray(concentration, float)}
    if wind_u is not None or wind_v is not None:
        arrays["wind_u"] = np.asarray(wind_u, float) if wind_u is not None else None
        arrays["wind_v"] = np.asarray(wind_v, float) if wind_v is not None else None
    if source_xy is not None:
        arrays["source_xy"] = np.asarray(source_xy, float)
    _validate({k: v for k, v in arrays.items()}, str(path))
    p = Path(path)
    with open(p, "wb") as fh:  # np.savez would append .npz to a name without it
        np.savez_compressed(fh, **arrays)
    return p


def load_frames(path: str | Path) -> dict:
    """Read and validate a frames file; a bad entry raises ConfigError naming it."""
    p = Path(path)
    check_file(p, "plume.path", FRAMES_FILE_LIMIT)  # a FIFO or a device would hang np.load
    try:
        with np.load(p, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except FileNotFoundError:
        raise ConfigError("plume.path", str(path), "no such file") from None
    except Exception as exc:  # zipfile/pickle/format errors from numpy
        raise ConfigError("plume.path", str(path), f"not a readable .npz file: {exc}") from None
    extra = set(arrays) - _KNOWN
    if extra:
        k = sorted(extra)[0]
        raise ConfigError(f"frames.{k}", str(arrays[k].shape), "unknown array in frames file")
    _validate(arrays, str(path))
    return arrays


def _validate(a: dict, origin: str) -> None:
    for key in ("t", "x", "y", "concentration"):
        if key not in a or a[key] is None:
            raise ConfigError(f"frames.{key}", None, f"missing in {origin}")
    for key, v in a.items():
        if v is not None and not np.issubdtype(np.asarray(v).dtype, np.number):
            raise ConfigError(f"frames.{key}", str(np.asarray(v).dtype), "must be numeric")
    for key in ("t", "x", "y"):
        v = a[key]
        if v.ndim != 1 or len(v) < (1 if key == "t" else 2):
            raise ConfigError(f"frames.{key}", str(v.shape), "must be 1-D (x, y: >= 2 points)")
        if not np.all(np.isfinite(v)):
            raise ConfigError(f"frames.{key}", "non-finite", "must be finite")
        if len(v) > 1 and not np.all(np.diff(v) > 0):
            raise ConfigError(f"frames.{key}", v.tolist()[:6], "must be strictly increasing")
    shape = (len(a["t"]), len(a["y"]), len(a["x"]))
    c = a["concentration"]
    if c.shape != shape:
        raise ConfigError("frames.concentration", str(c.shape), f"expected (T, ny, nx) = {shape}")
    if not np.all(np.isfinite(c)) or (c < 0).any():
        raise ConfigError("frames.concentration", float(np.nanmin(c)), "must be finite and >= 0")
    has_u, has_v = a.get("wind_u") is not None, a.get("wind_v") is not None
    if has_u != has_v:
        missing = "wind_v" if has_u else "wind_u"
        raise ConfigError(f"frames.{missing}", None, "wind_u and wind_v come together")
    for key in ("wind_u", "wind_v"):
        if a.get(key) is not None:
            w = a[key]
            if w.shape != shape:
                raise ConfigError(f"frames.{key}", str(w.shape), f"expected (T, ny, nx) = {shape}")
            if not np.all(np.isfinite(w)):
                raise ConfigError(f"frames.{key}", "non-finite", "must be finite")
    s = a.get("source_xy")
    if s is not None and (s.shape != (2,) or not np.all(np.isfinite(s))):
        raise ConfigError("frames.source_xy", str(s.shape), "must be 2 finite numbers")


def _bilinear_weights(grid: np.ndarray, q: np.ndarray):
    """Index i and weight w so value = (1-w) f[i] + w f[i+1]; clamped at the edges."""
    i = np.clip(np.searchsorted(grid, q, side="right") - 1, 0, len(grid) - 2)
    w = np.clip((q - grid[i]) / (grid[i + 1] - grid[i]), 0.0, 1.0)
    return i, w


class FramesPlume(Plume):
    def __init__(self, arrays: dict, source_xy=None, end: str = "loop", time_interp: str = "linear"):
        self.t = arrays["t"]
        self.x = arrays["x"]
        self.y = arrays["y"]
        self.c = arrays["concentration"]
        self.u = arrays.get("wind_u")
        self.v = arrays.get("wind_v")
        if source_xy is None:
            source_xy = arrays.get("source_xy", (float(self.x[0]), float(self.y.mean())))
        self.source_xy = np.asarray(source_xy, dtype=float)
        self.end = end
        self.time_interp = time_interp
        self.has_wind = self.u is not None
        self.reset(np.random.default_rng(0))

    @classmethod
    def from_config(cls, cfg) -> "FramesPlume":
        arrays = load_frames(cfg.path)
        src = cfg.source_xy
        if "source_xy" not in cfg.model_fields_set and "source_xy" in arrays:
            src = arrays["source_xy"]
        return cls(arrays, src, cfg.end, cfg.time_interp)

    def reset(self, rng: np.random.Generator) -> None:
        self.now = 0.0
        self._fi = (0, 0, 0.0)

    def step(self, t: float, dt: float, wind: np.ndarray) -> None:
        self.now = float(t)
        self._fi = self._frame_index(self.now)

    def _frame_index(self, t: float) -> tuple[int, int, float]:
        """(i, j, w): the field at t is (1-w) frame i + w frame j."""
        T = len(self.t)
        if T == 1:
            return 0, 0, 0.0
        ft = self.t[0] + t
        period = self.t[-1] - self.t[0]
        if ft >= self.t[-1]:
            if self.end == "clamp":
                return T - 1, T - 1, 0.0
            ft = self.t[0] + (ft - self.t[0]) % period
        i = int(np.clip(np.searchsorted(self.t, ft, side="right") - 1, 0, T - 2))
        w = (ft - self.t[i]) / (self.t[i + 1] - self.t[i])
        if self.time_interp == "hold":
            return (i + 1, i + 1, 0.0) if w >= 1.0 else (i, i, 0.0)
        return i, i + 1, float(np.clip(w, 0.0, 1.0))

    def _interp(self, field: np.ndarray, xy: np.ndarray, outside_zero: bool) -> np.ndarray:
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        ix, wx = _bilinear_weights(self.x, xy[:, 0])
        iy, wy = _bilinear_weights(self.y, xy[:, 1])
        i, j, wt = self._fi
        out = np.zeros(len(xy))
        for frame, w_t in ((i, 1.0 - wt), (j, wt)):
            if w_t == 0.0:
                continue
            f = field[frame]
            val = ((1 - wy) * ((1 - wx) * f[iy, ix] + wx * f[iy, ix + 1])
                   + wy * ((1 - wx) * f[iy + 1, ix] + wx * f[iy + 1, ix + 1]))
            out += w_t * val
        if outside_zero:
            outside = ((xy[:, 0] < self.x[0]) | (xy[:, 0] > self.x[-1])
                       | (xy[:, 1] < self.y[0]) | (xy[:, 1] > self.y[-1]))
            out[outside] = 0.0
        return out

    def concentration(self, xy: np.ndarray) -> np.ndarray:
        return self._interp(self.c, xy, outside_zero=True)

    def wind_at(self, xy: np.ndarray) -> np.ndarray | None:
        if not self.has_wind:
            return None
        return np.column_stack([self._interp(self.u, xy, False), self._interp(self.v, xy, False)])
