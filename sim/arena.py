"""The arena: walls, obstacle polygons, ROS map_server occupancy grids, and the geometry on them.

All obstacles end up as one array of line segments (the four walls, every polygon edge, and the
boundary edges of occupied grid cells merged into runs). Ray casting (the laser) and disc
clearance (collisions) are exact against those segments; "is this point inside an obstacle" uses
the polygons and the grid cells themselves.

Map files follow ROS map_server: a YAML with image, resolution, origin [x, y, yaw], negate,
occupied_thresh, free_thresh (and optional mode), and a PGM image (P5 binary or P2 ascii). The
image's first row is the top of the map; `origin` is the world pose of the lower-left pixel.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmd.errors import ConfigError

MAPS_DIR = Path(__file__).resolve().parent / "maps"
EXAMPLE_MAP = MAPS_DIR / "lab.yaml"

# --------------------------------------------------------------------------------------------
# PGM (netpbm grey map), P5 and P2


def read_pgm(path: str | Path) -> np.ndarray:
    """Read a P5 (binary) or P2 (ascii) PGM into a (rows, cols) uint16 array (row 0 = top).

    Use `read_pgm_with_maxval` to get the image's maxval as well.
    """
    img, _ = read_pgm_with_maxval(path)
    return img


def read_pgm_with_maxval(path: str | Path) -> tuple[np.ndarray, int]:
    """(image, maxval) of a P5 or P2 PGM; a malformed file raises ConfigError naming the part."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise ConfigError("map.image", str(path), "no such file") from None
    except OSError as exc:
        raise ConfigError("map.image", str(path), f"cannot read: {exc}") from None
    magic = data[:2]
    if magic not in (b"P5", b"P2"):
        raise ConfigError("map.image.magic", magic.decode("latin-1"), "a PGM starts with P5 or P2")
    # header: magic, width, height, maxval, separated by whitespace, '#' comments to end of line
    pos = 2
    fields: list[int] = []
    names = ("width", "height", "maxval")
    while len(fields) < 3:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if pos < len(data) and data[pos : pos + 1] == b"#":
            while pos < len(data) and data[pos : pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace() and data[pos : pos + 1] != b"#":
            pos += 1
        tok = data[start:pos]
        name = names[len(fields)]
        if not tok:
            raise ConfigError(f"map.image.{name}", None, "PGM header ends early")
        try:
            val = int(tok)
        except ValueError:
            raise ConfigError(f"map.image.{name}", tok.decode("latin-1"), "not an integer") from None
        if val <= 0 or (name == "maxval" and val > 65535):
            raise ConfigError(f"map.image.{name}", val, "out of range")
        fields.append(val)
    width, height, maxval = fields
    n = width * height
    if magic == b"P5":
        pos += 1  # exactly one whitespace byte after maxval
        itemsize = 1 if maxval < 256 else 2
        raw = data[pos : pos + n * itemsize]
        if len(raw) != n * itemsize:
            raise ConfigError(
                "map.image.pixels", len(raw) // itemsize, f"expected {n} pixels ({width}x{height})"
            )
        arr = np.frombuffer(raw, dtype=np.uint8 if itemsize == 1 else ">u2").astype(np.uint16)
    else:
        body = re.sub(rb"#[^\n\r]*", b" ", data[pos:])
        toks = body.split()
        if len(toks) < n:
            raise ConfigError("map.image.pixels", len(toks), f"expected {n} pixels ({width}x{height})")
        try:
            arr = np.array([int(t) for t in toks[:n]], dtype=np.int64)
        except ValueError:
            raise ConfigError("map.image.pixels", "non-integer", "P2 pixels must be integers") from None
        arr = arr.astype(np.uint16) if arr.min() >= 0 else arr
    if int(arr.max(initial=0)) > maxval or int(arr.min(initial=0)) < 0:
        raise ConfigError("map.image.pixels", int(arr.max()), f"pixel above maxval {maxval}")
    return arr.reshape(height, width), maxval


def write_pgm(path: str | Path, image: np.ndarray, binary: bool = True, maxval: int = 255) -> None:
    """Write a (rows, cols) array as P5 (binary) or P2 (ascii) PGM."""
    img = np.asarray(image)
    h, w = img.shape
    if binary:
        header = f"P5\n# written by swarmd sim\n{w} {h}\n{maxval}\n".encode()
        dtype = np.uint8 if maxval < 256 else ">u2"
        Path(path).write_bytes(header + img.astype(dtype).tobytes())
    else:
        lines = [f"P2\n# written by swarmd sim\n{w} {h}\n{maxval}"]
        lines += [" ".join(str(int(v)) for v in row) for row in img]
        Path(path).write_text("\n".join(lines) + "\n")


# --------------------------------------------------------------------------------------------
# map_server YAML (the flat subset it uses: key: scalar | [list])

_MAP_KEYS = {"image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode"}


def _scalar(text: str):
    t = text.strip()
    if len(t) >= 2 and t[0] == t[-1] and t[0] in "'\"":
        return t[1:-1]
    try:
        return int(t)
    except ValueError:
        pass
    try:
        return float(t)
    except ValueError:
        pass
    low = t.lower()
    if low in ("true", "false"):
        return low == "true"
    return t


def read_map_yaml(path: str | Path) -> dict:
    """Parse a map_server YAML into a dict (flat keys; values are numbers, strings or lists)."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ConfigError("arena.map", str(path), "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError("arena.map", str(path), f"cannot read: {exc}") from None
    out: dict = {}
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].rstrip()
        if not line.strip():
            continue
        if ":" not in line:
            raise ConfigError(f"map.line{lineno}", line.strip(), "expected 'key: value'")
        key, val = line.split(":", 1)
        key = key.strip()
        val = val.strip()
        if val.startswith("["):
            if not val.endswith("]"):
                raise ConfigError(f"map.{key}", val, "unterminated list")
            inner = val[1:-1].strip()
            out[key] = [_scalar(v) for v in inner.split(",")] if inner else []
        else:
            out[key] = _scalar(val)
    return out


@dataclass(frozen=True)
class OccupancyGrid:
    """occupied[r, c] is True where cell (r, c) blocks; row 0 is the lowest y (flipped from PGM)."""

    occupied: np.ndarray  # (rows, cols) bool, row index grows with y
    resolution: float  # m per cell
    origin: tuple[float, float]  # world (x, y) of the lower-left corner of cell (0, 0)

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy = np.atleast_2d(xy)
        c = np.floor((xy[:, 0] - self.origin[0]) / self.resolution).astype(np.int64)
        r = np.floor((xy[:, 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return r, c

    def occupied_at(self, xy: np.ndarray) -> np.ndarray:
        r, c = self.cell_of(xy)
        rows, cols = self.occupied.shape
        inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        out = np.zeros(len(r), dtype=bool)
        out[inside] = self.occupied[r[inside], c[inside]]
        return out

    def boundary_segments(self) -> np.ndarray:
        """Edges between occupied and free cells, merged into maximal straight runs: (S, 4)."""
        occ = self.occupied
        rows, cols = occ.shape
        res = self.resolution
        ox, oy = self.origin
        pad = np.zeros((rows + 2, cols + 2), dtype=bool)
        pad[1:-1, 1:-1] = occ
        segs = []
        # horizontal edges: between padded rows i and i+1 (world y = oy + i*res)
        hdiff = pad[1:, 1:-1] != pad[:-1, 1:-1]  # (rows+1, cols)
        for i in range(rows + 1):
            for start, stop in _runs(hdiff[i]):
                y = oy + i * res
                segs.append((ox + start * res, y, ox + stop * res, y))
        vdiff = pad[1:-1, 1:] != pad[1:-1, :-1]  # (rows, cols+1)
        for j in range(cols + 1):
            for start, stop in _runs(vdiff[:, j]):
                x = ox + j * res
                segs.append((x, oy + start * res, x, oy + stop * res))
        return np.array(segs, dtype=float).reshape(-1, 4)


def _runs(mask: np.ndarray):
    """(start, stop) index pairs of the True runs of a 1-D bool array."""
    if not mask.any():
        return []
    m = np.concatenate(([False], mask, [False])).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def resolve_map_path(path: str | Path) -> Path:
    p = Path(path)
    if p.exists() or p.is_absolute():
        return p
    alt = MAPS_DIR / p
    if alt.exists():
        return alt
    alt = MAPS_DIR / p.name
    return alt if alt.exists() else p


def load_map(path: str | Path, unknown_is_occupied: bool = True) -> OccupancyGrid:
    """Load a ROS map_server YAML + PGM pair into an OccupancyGrid."""
    ypath = resolve_map_path(path)
    meta = read_map_yaml(ypath)
    for key in ("image", "resolution", "origin", "occupied_thresh", "free_thresh"):
        if key not in meta:
            raise ConfigError(f"map.{key}", None, f"missing in {ypath}")
    unknown = set(meta) - _MAP_KEYS
    if unknown:
        k = sorted(unknown)[0]
        raise ConfigError(f"map.{k}", meta[k], "unknown map_server key")
    res = meta["resolution"]
    if isinstance(res, bool) or not isinstance(res, (int, float)) or not (res > 0 and math.isfinite(res)):
        raise ConfigError("map.resolution", res, "must be a number > 0 (m/cell)")
    origin = meta["origin"]
    if (
        not isinstance(origin, list)
        or len(origin) != 3
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in origin)
    ):
        raise ConfigError("map.origin", origin, "must be [x, y, yaw]")
    if origin[2] != 0:
        raise ConfigError("map.origin", origin, "a rotated map (yaw != 0) is not supported")
    negate = meta.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise ConfigError("map.negate", negate, "must be 0 or 1")
    thresholds = {}
    for key in ("occupied_thresh", "free_thresh"):
        v = meta[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 1:
            raise ConfigError(f"map.{key}", v, "must be a number in [0, 1]")
        thresholds[key] = float(v)
    if thresholds["free_thresh"] > thresholds["occupied_thresh"]:
        raise ConfigError("map.free_thresh", thresholds["free_thresh"], "must be <= occupied_thresh")
    mode = meta.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise ConfigError("map.mode", mode, "must be trinary, scale or raw")
    img_name = meta["image"]
    if not isinstance(img_name, str) or not img_name:
        raise ConfigError("map.image", img_name, "must be a file name")
    img_path = Path(img_name) if Path(img_name).is_absolute() else ypath.parent / img_name
    img, maxval = read_pgm_with_maxval(img_path)
    if mode == "raw":
        # raw: the pixel value is the occupancy in percent (0..100), as map_server does
        occ_p = img.astype(float) / 100.0
    else:
        v = img.astype(float) / maxval
        occ_p = v if negate else 1.0 - v
    occupied = occ_p > thresholds["occupied_thresh"]
    free = occ_p < thresholds["free_thresh"]
    if unknown_is_occupied:
        occupied = occupied | ~free
    return OccupancyGrid(
        occupied=np.ascontiguousarray(occupied[::-1]),
        resolution=float(res),
        origin=(float(origin[0]), float(origin[1])),
    )


# --------------------------------------------------------------------------------------------
# Arena


class Arena:
    """[0, width] x [0, height] with walls, obstacle polygons and an optional occupancy grid."""

    def __init__(
        self,
        width: float,
        height: float,
        polygons: list | None = None,
        grid: OccupancyGrid | None = None,
    ):
        self.width = float(width)
        self.height = float(height)
        self.polygons = [np.asarray(p, dtype=float).reshape(-1, 2) for p in (polygons or [])]
        self.grid = grid
        w, h = self.width, self.height
        segs = [np.array([[0, 0, w, 0], [w, 0, w, h], [w, h, 0, h], [0, h, 0, 0]], dtype=float)]
        for poly in self.polygons:
            nxt = np.roll(poly, -1, axis=0)
            segs.append(np.hstack([poly, nxt]))
        if grid is not None:
            segs.append(grid.boundary_segments())
        self.segments = np.vstack(segs)  # (S, 4): x0, y0, x1, y1
        self._a = self.segments[:, :2]
        self._e = self.segments[:, 2:] - self.segments[:, :2]
        self._len2 = np.maximum((self._e**2).sum(axis=1), 1e-300)

    @classmethod
    def from_config(cls, cfg) -> "Arena":
        """Build from a sim.config.ArenaConfig."""
        grid = None
        if cfg.map:
            grid = load_map(cfg.map, unknown_is_occupied=cfg.unknown_is_occupied)
        return cls(cfg.width_m, cfg.height_m, [list(p) for p in cfg.obstacles], grid)

    # ---- point queries

    def inside_obstacle(self, xy: np.ndarray) -> np.ndarray:
        """(K,) True where a point is outside the arena, inside a polygon or in an occupied cell."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        out = (xy[:, 0] < 0) | (xy[:, 0] > self.width) | (xy[:, 1] < 0) | (xy[:, 1] > self.height)
        for poly in self.polygons:
            out |= points_in_polygon(xy, poly)
        if self.grid is not None:
            out |= self.grid.occupied_at(xy)
        return out

    def segment_distance(self, xy: np.ndarray, seg_idx: np.ndarray | None = None) -> np.ndarray:
        """(K,) distance from each point to the nearest obstacle segment."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        a, e, l2 = self._a, self._e, self._len2
        if seg_idx is not None:
            a, e, l2 = a[seg_idx], e[seg_idx], l2[seg_idx]
        d = xy[:, None, :] - a[None, :, :]  # (K, S, 2)
        u = np.clip((d * e[None]).sum(-1) / l2[None], 0.0, 1.0)
        q = d - u[..., None] * e[None]
        return np.sqrt((q**2).sum(-1)).min(axis=1)

    def clearance(self, xy: np.ndarray, radius: float) -> np.ndarray:
        """(K,) free distance between a disc of `radius` at each point and the obstacles (<0 = overlap).

        A disc whose centre is inside an obstacle gets a negative clearance whatever its size.
        """
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        c = self.segment_distance(xy) - radius
        inside = self.inside_obstacle(xy)
        return np.where(inside, -np.abs(c) - radius, c)

    def segments_near(self, xy: np.ndarray, reach: float) -> np.ndarray:
        """Indices of segments whose nearest point is within `reach` of point xy (2,)."""
        xy = np.asarray(xy, dtype=float)
        d = xy[None, :] - self._a
        u = np.clip((d * self._e).sum(-1) / self._len2, 0.0, 1.0)
        q = d - u[:, None] * self._e
        return np.flatnonzero((q**2).sum(-1) <= reach * reach)

    # ---- ray casting

    def cast(self, origin: np.ndarray, angles: np.ndarray, max_range: float) -> np.ndarray:
        """(M,) distance along each world-frame ray angle from `origin` to the first segment hit.

        np.inf where nothing is hit within max_range. `angles` must be sorted ascending. Each
        segment is tested only against the beams inside the angular interval it subtends from
        the origin, so the work grows with the beams that can hit, not with beams x segments.
        """
        origin = np.asarray(origin, dtype=float)
        angles = np.asarray(angles, dtype=float)
        out = np.full(len(angles), np.inf)
        idx = self.segments_near(origin, max_range)
        if len(idx) == 0:
            return out
        a0 = self._a[idx] - origin  # (S, 2) start point relative to the origin
        e = self._e[idx]
        a1 = a0 + e
        th0 = np.arctan2(a0[:, 1], a0[:, 0])
        span = np.arctan2(a1[:, 1], a1[:, 0]) - th0
        span = (span + np.pi) % (2 * np.pi) - np.pi  # the arc the segment subtends, |span| < pi
        lo = th0 + np.minimum(span, 0.0) - _ANGLE_SLACK
        width = np.abs(span) + 2 * _ANGLE_SLACK
        beam, seg = _window_pairs(angles, lo, width)
        if len(beam) == 0:
            return out
        dx, dy = np.cos(angles[beam]), np.sin(angles[beam])
        ex, ey = e[seg, 0], e[seg, 1]
        ax, ay = a0[seg, 0], a0[seg, 1]
        denom = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (ax * ey - ay * ex) / denom
            u = (ax * dy - ay * dx) / denom
        ok = (denom != 0) & (t >= 0) & (t <= max_range) & (u >= -1e-12) & (u <= 1 + 1e-12)
        np.minimum.at(out, beam[ok], t[ok])
        return out


#: beams this close (rad) outside a segment's angular interval are still tested against it
_ANGLE_SLACK = 1e-9


def _window_pairs(angles: np.ndarray, lo: np.ndarray, width: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(beam index, window index) for every sorted beam angle inside [lo_k, lo_k + width_k].

    Windows are angles modulo 2 pi; each is tried at its own turn and one turn either side,
    relative to the middle of the beams, so beams anywhere on the real line are matched.
    """
    turns = np.round((angles[0] + angles[-1]) / 2 / (2 * np.pi))
    shift = 2 * np.pi * (turns + np.array([-1.0, 0.0, 1.0]))[:, None]  # (3, 1)
    start = (lo[None, :] + shift).ravel()
    first = np.searchsorted(angles, start, side="left")
    last = np.searchsorted(angles, start + np.tile(width, 3), side="right")
    counts = np.maximum(last - first, 0)
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    offsets = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    beam = np.repeat(first, counts) + offsets
    window = np.repeat(np.tile(np.arange(len(lo)), 3), counts)
    return beam, window


def points_in_polygon(xy: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd rule point-in-polygon, vectorised over points."""
    x, y = xy[:, 0][:, None], xy[:, 1][:, None]
    x0, y0 = poly[:, 0][None], poly[:, 1][None]
    x1, y1 = np.roll(poly[:, 0], -1)[None], np.roll(poly[:, 1], -1)[None]
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return (crosses & (x < xint)).sum(axis=1) % 2 == 1


def cast_discs(
    origin: np.ndarray, angles: np.ndarray, centres: np.ndarray, radius: float
) -> np.ndarray:
    """(M,) distance along each ray to the first of the given discs (np.inf if none).

    `angles` must be sorted ascending (a scanner's beams are). Only the beams inside each disc's
    angular window (bearing +- asin(radius / distance)) are tested, so the work grows with the
    beams that can hit, not with beams x discs.
    """
    angles = np.asarray(angles, dtype=float)
    out = np.full(len(angles), np.inf)
    oc = np.asarray(centres, dtype=float).reshape(-1, 2) - origin  # (N, 2)
    if len(oc) == 0:
        return out
    dist = np.hypot(oc[:, 0], oc[:, 1])
    half = np.arcsin(np.clip(radius / np.maximum(dist, 1e-12), 0.0, 1.0))
    bearing = np.arctan2(oc[:, 1], oc[:, 0])
    beam, which = _window_pairs(angles, bearing - half, 2 * half)
    if len(beam) == 0:
        return out
    c = oc[which]
    proj = np.cos(angles[beam]) * c[:, 0] + np.sin(angles[beam]) * c[:, 1]
    gap = radius * radius - (dist[which] ** 2 - proj**2)
    with np.errstate(invalid="ignore"):
        t = proj - np.sqrt(gap)
    ok = (gap >= 0) & (t >= 0)
    np.minimum.at(out, beam[ok], t[ok])
    return out
