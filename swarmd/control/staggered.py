"""Two staggered cross-wind rows: the free layout the coverage model prefers to one line.

The model's best free placements (docs/science.md, section 5) put sensors at several distances
along the wind: the footprint of a sensor is a lobe upwind of it, pinched at the sensor and widest
about 0.6 of its length upwind, so a second row behind the first fills the notches a single line
leaves. Searching two-row layouts with the coverage model (docs/experiments.md, "The third arm")
gives the shape used here: each row a cross-wind line with spacing D1, the rows shifted by D1/2
across the wind and ``DEPTH_D1`` x D1 apart along it. At 0.5 m/s (E-F, k = 50) ten sensors in two
rows at D1 = 1.5 m cover 122 m^2 against 106 m^2 for the best line; five cover 53 against 50.

Local rule. Robot i ranks the robots it sees (itself included) by their cross-wind coordinate;
even ranks belong to the front (upwind) row, odd ranks to the back row. For each neighbour j within
Delta_d, in i's wind frame (X along the wind, Y across):

* across: a neighbour one rank away is held D1/2 away (a spring like eq 12: mu1 when closer, mu2
  when farther); any other neighbour is only pushed away inside D1/2;
* along: every neighbour is pulled to the rows' offset, X_ij = (row_i - row_j) L (a spring like
  eq 13, gain mu3);
* both springs are as stiff as eqs 12-13 within one gap D1/2 of their target (force mu x error /
  gap^2) and bounded beyond it (mu / gap), so a robot far from its place heads there at full
  speed without the 1/|p|^2 fall-off that would stall a 5 D1 move.

The ranks are the same for every robot when each sees the whole swarm: then the pair forces are
equal and opposite and the rows assemble without defects (a zigzag rule that decides rows from
pairs alone leaves stable three-row kinks). The neighbourhood must therefore span the swarm:
Delta_d >= `range_d1(n)` x D1 (about 6.7 D1 for ten robots), which the campaign spec checks.
"""

from __future__ import annotations

import math

import numpy as np

from swarmd.control.frames import cross_axis, from_wind_frame, to_wind_frame, unit_wind
from swarmd.control.metrics import count_groups
from swarmd.errors import ConfigError

#: row depth (along the wind) in units of D1 (the spacing within a row)
DEPTH_D1 = 5.0


def range_d1(n: int) -> float:
    """The neighbourhood (Delta_d, in D1) in which each of n robots sees the whole ideal layout."""
    return 1.05 * math.hypot(max(int(n) - 1, 1) * 0.5, DEPTH_D1)


def neighbourhood_ranks(y, owner, mask) -> tuple[np.ndarray, np.ndarray]:
    """(rank of each edge's robot, rank of each edge's neighbour) across the wind, among the robots
    the edge's owner sees (itself included), counted from its right (-Y) side.

    y (E,): the neighbour's cross-wind coordinate relative to the owner (-Y_ij); owner (E,)
    non-decreasing; mask (E,): edges that count."""
    y = np.asarray(y, dtype=float)
    owner = np.asarray(owner, dtype=np.int64)
    valid = np.asarray(mask, dtype=bool)
    if len(y) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    key = np.where(valid, y, np.inf)
    order = np.lexsort((key, owner))
    sorted_owner = owner[order]
    first = np.searchsorted(sorted_owner, sorted_owner, side="left")
    position = np.empty(len(y), dtype=np.int64)
    position[order] = np.arange(len(y)) - first
    rank_j = position + (y > 0)
    left = np.bincount(owner, weights=(valid & (y < 0)).astype(float), minlength=int(owner.max()) + 1)
    return left.astype(np.int64)[owner], rank_j


def _spring(err, scale, gain_in, gain_out):
    """A spring on an offset error, as stiff as eqs 12-13 at the gap and bounded beyond it: gain
    gain_in where err < 0 (too close), gain_out where err > 0."""
    gain = np.where(err < 0, gain_in, gain_out)
    return -gain * np.clip(err / scale, -1.0, 1.0) / scale


def staggered_pair_forces(p_ij, u, d1, d2_factor, mu1, mu2, mu3, softening, owner=None, mask=None) -> np.ndarray:
    """Force of each neighbour j on robot i, edge by edge: p_ij (E, 2), u (E, 2), d1 (E,); owner
    (E,) and mask (E,) as the brain gives them (without owner, every edge is its own robot)."""
    p_ij = np.asarray(p_ij, dtype=float)
    u = np.asarray(u, dtype=float)
    d1 = np.asarray(d1, dtype=float)
    n = len(p_ij)
    owner = np.arange(n) if owner is None else np.asarray(owner, dtype=np.int64)
    mask = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    gap = 0.5 * d1
    depth = DEPTH_D1 * d1
    x, y = to_wind_frame(p_ij[:, None, :], u)
    x, y = x[:, 0], y[:, 0]
    rank_i, rank_j = neighbourhood_ranks(-y, owner, mask)
    side = np.sign(y)
    side = np.where(side == 0, np.sign(rank_i - rank_j), side)
    side = np.where(side == 0, 1.0, side)
    ay = np.abs(y)
    # across the wind: cross-wind neighbours (ranks one apart) held D1/2 apart, like eq 12 (mu1
    # inside, mu2 beyond); any other pair only pushed apart inside D1/2
    adjacent = np.abs(rank_i - rank_j) == 1
    f_across = np.where(adjacent, _spring(ay - gap, gap, mu1, mu2), np.where(ay < gap, _spring(ay - gap, gap, mu1, 0.0), 0.0))
    f_across = f_across * side
    # along the wind: every pair to its rows' offset (even ranks in front, odd ones L behind), like eq 13
    err = x - ((rank_i % 2) - (rank_j % 2)) * depth
    f_along = _spring(err, gap, mu3, mu3)
    return from_wind_frame(f_along, f_across, u)


def staggered_metric(positions, wind_dir, d1_m: float) -> dict:
    """How far a swarm is from two staggered rows: robots sorted across the wind should alternate
    rows, with cross-wind gaps D1/2 and along-wind steps of +-L between neighbours.

    ``gap_rel_error`` / ``gap_max_rel_error``: mean / max of |g_k - D1/2| / (D1/2) over the
    cross-wind gaps; ``step_rel_error`` / ``step_max_rel_error``: of ||a_{k+1} - a_k| - L| / D1 over
    the along-wind steps between cross-wind neighbours; ``alternates``: the steps change sign at
    every robot (a zigzag, not a slope); ``row_spread_m``: the largest along-wind spread within a
    row; ``n_groups``: robots linked within 1.2 x the neighbour distance sqrt(L^2 + (D1/2)^2);
    ``error`` = gap_rel_error + step_rel_error (0 for the ideal layout)."""
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 2 or not np.all(np.isfinite(pos)):
        raise ConfigError("positions", pos.shape, "must be a finite (N, 2) array")
    if not (isinstance(d1_m, (int, float, np.floating)) and np.isfinite(d1_m) and d1_m > 0):
        raise ConfigError("d1_m", d1_m, "must be a finite number > 0")
    n = len(pos)
    gap, depth = 0.5 * float(d1_m), DEPTH_D1 * float(d1_m)
    out = {"n_robots": n, "d1_m": float(d1_m), "depth_m": depth, "gap_mean_m": 0.0, "gap_rel_error": 0.0,
           "gap_max_rel_error": 0.0, "step_rel_error": 0.0, "step_max_rel_error": 0.0, "alternates": True,
           "row_spread_m": 0.0, "n_groups": 1 if n else 0, "error": 0.0}
    if n < 2:
        return out
    e = unit_wind(np.asarray(wind_dir, dtype=float))
    a, c = pos @ e, pos @ cross_axis(e)
    order = np.argsort(c, kind="stable")
    a, c = a[order], c[order]
    gaps = np.diff(c)
    steps = np.diff(a)
    g_rel = np.abs(gaps - gap) / gap
    s_rel = np.abs(np.abs(steps) - depth) / float(d1_m)
    alternates = bool(np.all(steps[1:] * steps[:-1] < 0)) if len(steps) > 1 else True
    rows = [a[0::2], a[1::2]]
    spread = max(float(r.max() - r.min()) if len(r) else 0.0 for r in rows)
    out.update(gap_mean_m=float(gaps.mean()), gap_rel_error=float(g_rel.mean()), gap_max_rel_error=float(g_rel.max()),
               step_rel_error=float(s_rel.mean()), step_max_rel_error=float(s_rel.max()), alternates=alternates,
               row_spread_m=spread, n_groups=count_groups(pos, 1.2 * math.hypot(depth, gap)),
               error=float(g_rel.mean() + s_rel.mean()))
    return out


def staggered_holds(m: dict, d1: float, limits) -> bool:
    """The rows are in place: every cross-wind gap and along-wind step within tolerance, a zigzag,
    each row straight, one group."""
    if m["n_robots"] < 2:
        return True
    return bool(m["gap_max_rel_error"] <= limits.gap_max_rel_error and m["alternates"]
                and m["step_max_rel_error"] <= limits.spread_max_d1
                and m["row_spread_m"] <= limits.spread_max_d1 * d1 and m["n_groups"] == 1)


def staggered_layout(n: int, d1: float) -> np.ndarray:
    """The ideal layout of n robots, wind frame (along, across), centred across the wind; the front
    (upwind) row at along = 0, the other row `L` downwind of it."""
    k = np.arange(int(n))
    across = (k - (n - 1) / 2.0) * 0.5 * d1
    along = np.where(k % 2 == 0, 0.0, DEPTH_D1 * d1)
    return np.column_stack([along, across])
