"""Laser ray casting for many robots at once: walls, obstacle segments and other robots' discs.

Every robot's beams share one set of robot-frame angles (sorted ascending). For each pair
(robot, segment) or (robot, disc) that can be seen within `reach`, only the beams inside the
angular window the target subtends are tested, so the work grows with the beams that can hit,
not with robots x beams x targets. The hits of all pairs land in one (P, M) array through
np.minimum.at, so a robot's scan never depends on which other robots were cast with it.
"""

from __future__ import annotations

import numpy as np

#: beams this close (rad) outside a target's angular window are still tested against it
ANGLE_SLACK = 1e-9
_TWO_PI = 2.0 * np.pi


def _wrap(a):
    return np.mod(a + np.pi, _TWO_PI) - np.pi


def window_pairs(angles: np.ndarray, lo: np.ndarray, width: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(beam index, window index) for every sorted robot-frame beam angle inside a window
    [lo_k, lo_k + width_k] (angles modulo 2 pi: each window is tried at -2pi, 0 and +2pi)."""
    lo = _wrap(np.asarray(lo, dtype=float))
    width = np.asarray(width, dtype=float)
    shift = _TWO_PI * np.array([-1.0, 0.0, 1.0])[:, None]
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


def point_segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """(P, S) distance from each point to each segment (x0, y0, x1, y1)."""
    a = segments[:, :2]
    e = segments[:, 2:] - a
    l2 = np.maximum((e**2).sum(axis=1), 1e-300)
    d = points[:, None, :] - a[None, :, :]
    u = np.clip((d * e[None]).sum(-1) / l2[None], 0.0, 1.0)
    q = d - u[..., None] * e[None]
    return np.sqrt((q**2).sum(-1))


def segment_candidates(segments: np.ndarray, origins: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """(origin index, segment index) of every segment within `reach` of an origin."""
    p_out, s_out = [], []
    chunk = max(1, 2_000_000 // max(1, len(segments)))
    for s in range(0, len(origins), chunk):
        d = point_segment_distance(origins[s : s + chunk], segments)
        pi, si = np.nonzero(d <= reach)
        p_out.append(pi + s)
        s_out.append(si)
    if not p_out:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(p_out), np.concatenate(s_out)


def cast_segments(segments: np.ndarray, origins: np.ndarray, headings: np.ndarray, angles: np.ndarray,
                  reach: float, out: np.ndarray) -> None:
    """Lower `out` (P, M) to the distance along each beam to the first segment hit within reach."""
    if len(segments) == 0 or len(origins) == 0:
        return
    p, s = segment_candidates(segments, origins, reach)
    if len(p) == 0:
        return
    a0 = segments[s, :2] - origins[p]
    e = segments[s, 2:] - segments[s, :2]
    a1 = a0 + e
    th0 = np.arctan2(a0[:, 1], a0[:, 0])
    span = _wrap(np.arctan2(a1[:, 1], a1[:, 0]) - th0)  # the arc the segment subtends, |span| < pi
    lo = th0 + np.minimum(span, 0.0) - ANGLE_SLACK - headings[p]
    beam, k = window_pairs(angles, lo, np.abs(span) + 2 * ANGLE_SLACK)
    if len(beam) == 0:
        return
    world = headings[p[k]] + angles[beam]
    dx, dy = np.cos(world), np.sin(world)
    ex, ey = e[k, 0], e[k, 1]
    ax, ay = a0[k, 0], a0[k, 1]
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ax * ey - ay * ex) / denom
        u = (ax * dy - ay * dx) / denom
    ok = (denom != 0) & (t >= 0) & (t <= reach) & (u >= -1e-12) & (u <= 1 + 1e-12)
    m = out.shape[1]
    np.minimum.at(out.reshape(-1), p[k][ok] * m + beam[ok], t[ok])


def cast_discs(origins: np.ndarray, headings: np.ndarray, angles: np.ndarray, centres: np.ndarray,
               owner: np.ndarray, target: np.ndarray, radius: float, reach: float, out: np.ndarray) -> None:
    """Lower `out` (P, M) to the distance along each beam to the first disc hit within reach.

    (owner[k], target[k]) lists which origin can see which disc centre (centres indexed like
    origins: robots see each other)."""
    if len(owner) == 0:
        return
    oc = centres[target] - origins[owner]
    dist = np.hypot(oc[:, 0], oc[:, 1])
    half = np.arcsin(np.clip(radius / np.maximum(dist, 1e-12), 0.0, 1.0))
    bearing = np.arctan2(oc[:, 1], oc[:, 0])
    beam, k = window_pairs(angles, bearing - half - headings[owner], 2 * half)
    if len(beam) == 0:
        return
    c = oc[k]
    world = headings[owner[k]] + angles[beam]
    proj = np.cos(world) * c[:, 0] + np.sin(world) * c[:, 1]
    gap = radius * radius - (dist[k] ** 2 - proj**2)
    with np.errstate(invalid="ignore"):
        t = proj - np.sqrt(gap)
    ok = (gap >= 0) & (t >= 0) & (t <= reach)
    m = out.shape[1]
    np.minimum.at(out.reshape(-1), owner[k][ok] * m + beam[ok], t[ok])
