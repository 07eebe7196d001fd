"""The arena: walls, obstacle polygons, ROS map_server occupancy grids, and the geometry on them.

All obstacles end up as one array of line segments (the four walls, every polygon edge, and the
boundary edges of occupied grid cells merged into runs). Ray casting (the laser) and disc
clearance (collisions) are exact against those segments; "is this point inside an obstacle" uses
the polygons and the grid cells themselves.

Map files (ROS map_server YAML + PGM) are read and checked by sim/mapfile.py; its names are
re-exported here for the callers that know them from this module.
"""

from __future__ import annotations

import numpy as np

from sim.mapfile import (  # noqa: F401  (re-exported)
    EXAMPLE_MAP,
    MAPS_DIR,
    OccupancyGrid,
    load_map,
    read_map_yaml,
    read_pgm,
    read_pgm_with_maxval,
    resolve_map_path,
    write_pgm,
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
