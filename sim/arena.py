"""The arena: walls, obstacle polygons, ROS map_server occupancy grids, and the geometry on them.

All obstacles end up as one array of line segments (the four walls, every polygon edge, and the
boundary edges of occupied grid cells merged into runs). Ray casting (the laser, sim/raycast.py) and disc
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


def points_in_polygon(xy: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd rule point-in-polygon, vectorised over points."""
    x, y = xy[:, 0][:, None], xy[:, 1][:, None]
    x0, y0 = poly[:, 0][None], poly[:, 1][None]
    x1, y1 = np.roll(poly[:, 0], -1)[None], np.roll(poly[:, 1], -1)[None]
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return (crosses & (x < xint)).sum(axis=1) % 2 == 1
