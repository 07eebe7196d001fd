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
    i, j = i[keep], j[keep]
    order = np.lexsort((j, i))
    return i[order], j[order]


def directed(i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both directions of undirected pairs, sorted by (owner, other): the edge lists the brain
    takes (each robot's peers in index order, i.e. robot-id order)."""
    a = np.concatenate([i, j])
    b = np.concatenate([j, i])
    order = np.lexsort((b, a))
    return a[order], b[order]
