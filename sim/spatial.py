"""Which robots are near which: candidate pairs from a spatial index, decided by one exact test.

`close_pairs(points, groups, radius)` returns every pair (i, j), i < j, of points in the same
group (trial) with |p_i - p_j| <= radius, sorted by (i, j). Small groups are checked densely;
large ones go through scipy's cKDTree (queried with a small margin), and every candidate is then
decided by the same arithmetic, so the answer never depends on which path ran. The world uses it
for collisions and for the robots a laser can see; the batch engine for each robot's peers
within Delta_d (the stand-in for what Zenoh delivers).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

#: groups up to this size are checked densely (an N x N pass is cheaper than building a tree)
DENSE_MAX = 48


def _exact(points: np.ndarray, i: np.ndarray, j: np.ndarray, radius: float) -> np.ndarray:
    d = points[i] - points[j]
    return (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) <= radius * radius


def close_pairs(points, groups=None, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(i, j) index arrays (int64) of close pairs, i < j, sorted by i then j.

    points (R, 2); groups (R,) integers, non-decreasing (robots of one trial are contiguous), or
    None for one group. Non-finite points are never close to anything."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    r = len(pts)
    empty = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    if r < 2 or not radius >= 0:
        return empty
    if groups is None:
        groups = np.zeros(r, dtype=np.int64)
    groups = np.asarray(groups, dtype=np.int64)
    finite = np.all(np.isfinite(pts), axis=1)
    starts = np.flatnonzero(np.r_[True, groups[1:] != groups[:-1]])
    sizes = np.diff(np.r_[starts, r])
    if sizes.max() <= DENSE_MAX:
        n = int(sizes.max())
        # all pairs within each group: a (groups, n, n) upper triangle, padded groups masked
        iu, ju = np.triu_indices(n, 1)
        base = starts[:, None]
        ok = (iu[None, :] < sizes[:, None]) & (ju[None, :] < sizes[:, None])
        i = (base + iu[None, :])[ok]
        j = (base + ju[None, :])[ok]
    else:
        # one tree over every group, groups pushed far apart along x so they never meet
        span = float(np.nanmax(np.abs(pts[finite]))) if finite.any() else 0.0
        shift = groups.astype(float) * (4.0 * span + 8.0 * radius + 16.0)
        q = np.where(finite[:, None], pts, 0.0) + np.column_stack([shift, np.zeros(r)])
        pairs = cKDTree(q).query_pairs(radius * (1 + 1e-9) + 1e-12, output_type="ndarray")
        if len(pairs) == 0:
            return empty
        i, j = pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64)
        swap = i > j
        i, j = np.where(swap, j, i), np.where(swap, i, j)
        same = groups[i] == groups[j]
        i, j = i[same], j[same]
    keep = finite[i] & finite[j] & _exact(pts, i, j, radius)
    return _sorted(i[keep], j[keep], r)


def _sorted(i: np.ndarray, j: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Pairs sorted by (i, j) through one integer key."""
    key = np.sort(i * n + j)
    return key // n, key % n


def directed(i: np.ndarray, j: np.ndarray, n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Both directions of undirected pairs, sorted by (owner, other): the edge lists the brain
    takes (each robot's peers in index order, i.e. robot-id order). `n`: the number of points."""
    a = np.concatenate([i, j])
    b = np.concatenate([j, i])
    if n is None:
        n = int(max(a.max(), b.max())) + 1 if len(a) else 1
    return _sorted(a, b, n)


class PairCache:
    """close_pairs for points that move a little each tick (a Verlet list): the candidates are
    the pairs within radius + skin when the list was built, and every call decides them again
    with the exact test, so the answer is always exactly close_pairs(points, groups, radius). The
    list is rebuilt once any point has moved more than (skin - radius growth) / 2 since, or the
    points or groups changed."""

    def __init__(self, skin: float):
        self.skin = float(skin)
        self._ref: np.ndarray | None = None
        self._groups: np.ndarray | None = None
        self._built_radius = -1.0
        self._ci = self._cj = np.zeros(0, dtype=np.int64)
        self._dir = None  # (owner, other, candidate index) of the directed candidates, sorted
        self.rebuilds = 0

    def pairs(self, points, groups, radius: float) -> tuple[np.ndarray, np.ndarray]:
        i, j, _keep = self._decide(points, groups, radius)
        return i, j

    def edges(self, points, groups, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """directed(*pairs(...)) without sorting each call: (owner, other) sorted by owner, then other."""
        _i, _j, keep = self._decide(points, groups, radius)
        if self._dir is None:
            n = len(self._ref)
            a = np.concatenate([self._ci, self._cj])
            b = np.concatenate([self._cj, self._ci])
            src = np.concatenate([np.arange(len(self._ci)), np.arange(len(self._ci))])
            order = np.argsort(a * n + b, kind="stable")
            self._dir = (a[order], b[order], src[order])
        a, b, src = self._dir
        k = keep[src]
        return a[k], b[k]

    def _decide(self, points, groups, radius: float):
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        g = np.zeros(len(pts), dtype=np.int64) if groups is None else np.asarray(groups, dtype=np.int64)
        fresh = (self._ref is None or self._ref.shape != pts.shape or not np.array_equal(self._groups, g))
        if not fresh:
            moved = np.sqrt(((pts - self._ref) ** 2).sum(-1))
            moved = np.where(np.isfinite(moved), moved, np.inf)
            fresh = 2.0 * float(moved.max(initial=0.0)) + float(radius) > self._built_radius
        if fresh:
            self._built_radius = float(radius) + self.skin
            self._ci, self._cj = close_pairs(pts, g, self._built_radius)
            self._ref, self._groups = pts.copy(), g.copy()
            self._dir = None
            self.rebuilds += 1
        i, j = self._ci, self._cj
        if len(i) == 0:
            return i, j, np.zeros(0, dtype=bool)
        keep = np.all(np.isfinite(pts[i]), axis=1) & np.all(np.isfinite(pts[j]), axis=1) & _exact(pts, i, j, radius)
        return i[keep], j[keep], keep
