"""How far a swarm is from its formation: the cross-wind line's metric (Conclusions 1 and 2 of
the paper) and the nearest-neighbour metric of the isotropic hyperball.

With the wind frame of eq 10 (along-wind coordinate a, cross-wind coordinate c):

* ``along_wind_spread_m`` = max(a) - min(a): the depth of the swarm along the wind; 0 for a
  perfect cross-wind line. (max - min rather than the std, so one straggler counts fully.)
* the robots sorted by c give N - 1 neighbour gaps g_k; ``gap_mean_m`` is their mean,
  ``gap_rel_error`` = mean_k |g_k - D1| / D1 and ``gap_max_rel_error`` = max_k |g_k - D1| / D1.
* ``error`` = along_wind_spread_m / D1 + gap_rel_error: dimensionless, 0 for the optimal line.

The metric is over the whole swarm. If Delta_d splits the swarm into several groups (several
short lines, or lines one behind the other), the split shows as a large gap or a large spread,
so a split swarm is never "a line"; ``n_groups`` counts the groups (robots linked by chains of
neighbours no farther apart than ``link_m``, by default Delta_d when given, else 2 D1).
"""

from __future__ import annotations

import numpy as np

from swarmd.control.frames import cross_axis, unit_wind
from swarmd.errors import ConfigError


def _check(positions, wind_dir, d1_m) -> tuple[np.ndarray, np.ndarray]:
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ConfigError("positions", pos.shape, "must be an (N, 2) array")
    if not np.all(np.isfinite(pos)):
        raise ConfigError("positions", "non-finite", "every position must be finite")
    wind = np.asarray(wind_dir, dtype=float)
    if wind.shape != (2,) or not np.all(np.isfinite(wind)) or not np.any(wind):
        raise ConfigError("wind_dir", wind_dir, "must be a finite, non-zero 2-vector")
    if not (isinstance(d1_m, (int, float)) and np.isfinite(d1_m) and d1_m > 0):
        raise ConfigError("d1_m", d1_m, "must be a finite number > 0")
    return pos, unit_wind(wind)


def count_groups(positions, link_m: float) -> int:
    """Connected components of the graph linking robots no more than `link_m` apart."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    n = len(pos)
    if n == 0:
        return 0
    pairs = cKDTree(pos).query_pairs(float(link_m), output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) else \
        coo_matrix((n, n))
    return int(connected_components(graph, directed=False)[0])


def formation_error(positions, wind_dir, d1_m: float, link_m: float | None = None) -> dict:
    """Formation metrics of positions (N, 2) for a wind direction (2,) and desired spacing D1."""
    pos, u = _check(positions, wind_dir, d1_m)
    a = pos @ u
    c = pos @ cross_axis(u)
    n = len(pos)
    spread = float(a.max() - a.min()) if n else 0.0
    gaps = np.diff(np.sort(c))
    rel = np.abs(gaps - d1_m) / d1_m
    gap_rel = float(rel.mean()) if gaps.size else 0.0
    return {
        "n_robots": n,
        "d1_m": float(d1_m),
        "along_wind_spread_m": spread,
        "along_wind_std_m": float(a.std()) if n else 0.0,
        "gap_mean_m": float(gaps.mean()) if gaps.size else 0.0,
        "gap_min_m": float(gaps.min()) if gaps.size else 0.0,
        "gap_max_m": float(gaps.max()) if gaps.size else 0.0,
        "gap_rel_error": gap_rel,
        "gap_max_rel_error": float(rel.max()) if gaps.size else 0.0,
        "error": spread / d1_m + gap_rel,
        "n_groups": count_groups(pos, link_m if link_m is not None else 2.0 * d1_m),
        "line_length_m": float(c.max() - c.min()) if n else 0.0,
    }


def is_line(positions, wind_dir, d1_m: float, spread_tol: float = 0.1, gap_tol: float = 0.1) -> bool:
    """True when the swarm is one cross-wind line: along-wind spread <= spread_tol * D1 and
    every neighbour gap within gap_tol * D1 of D1."""
    m = formation_error(positions, wind_dir, d1_m)
    return bool(m["along_wind_spread_m"] <= spread_tol * d1_m and m["gap_max_rel_error"] <= gap_tol)


def nearest_neighbour_metrics(positions, d1_m: float) -> dict:
    """The hyperball's metric: each robot's nearest-neighbour distance nn_i against D1.

    ``nn_rel_error`` = mean_i |nn_i - D1| / D1, ``nn_max_rel_error`` = max_i of the same,
    ``nn_mean_m`` = mean_i nn_i (the spacing the swarm settled at)."""
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ConfigError("positions", pos.shape, "must be an (N, 2) array")
    if not (isinstance(d1_m, (int, float, np.floating)) and np.isfinite(d1_m) and d1_m > 0):
        raise ConfigError("d1_m", d1_m, "must be a finite number > 0")
    n = len(pos)
    out = {"n_robots": n, "d1_m": float(d1_m), "nn_mean_m": 0.0, "nn_rel_error": 0.0, "nn_max_rel_error": 0.0}
    if n < 2:
        return out
    from scipy.spatial import cKDTree

    nn = cKDTree(pos).query(pos, k=2)[0][:, 1]
    rel = np.abs(nn - d1_m) / d1_m
    out.update(nn_mean_m=float(nn.mean()), nn_rel_error=float(rel.mean()), nn_max_rel_error=float(rel.max()))
    return out
