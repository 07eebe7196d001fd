"""The formation forces of a whole swarm at once, from positions only (no messages).

Used by the launcher's force-field plots, the supervisor's checks and the tests. Each robot uses
its own measured wind (rows of `wind`), hence its own D1, D2 and Delta_d, and sees only the
robots within its Delta_d, exactly as the per-robot `Controller` does.
"""

from __future__ import annotations

import numpy as np

from swarmd.control.frames import pairwise_offsets, unit_wind
from swarmd.control.hyperball import hyperball_force
from swarmd.control.lineup import lineup_force, neighbour_mask
from swarmd.control.params import ControlParams
from swarmd.law import SpacingLaw


def swarm_distances(wind, params: ControlParams, law: SpacingLaw) -> np.ndarray:
    """(N, 3) array of (D1, D2, Delta_d) for each robot's measured wind (N, 2)."""
    speeds = np.linalg.norm(np.asarray(wind, dtype=float), axis=-1)
    return np.array([params.distances(float(s), law) for s in np.atleast_1d(speeds)])


def swarm_formation_forces(positions, wind, params: ControlParams, law: SpacingLaw) -> np.ndarray:
    """F_cr (eq 15, or the hyperball force) on every robot: positions (N, 2), wind (N, 2) or (2,)."""
    positions = np.asarray(positions, dtype=float)
    n = positions.shape[0]
    wind = np.broadcast_to(np.asarray(wind, dtype=float), (n, 2))
    u = unit_wind(wind)
    dist = swarm_distances(wind, params, law)
    d1, d2, dd = dist[:, 0], dist[:, 1], dist[:, 2]
    p_ij = pairwise_offsets(positions)
    mask = neighbour_mask(p_ij, dd) & ~np.eye(n, dtype=bool)
    if params.formation == "hyperball":
        return hyperball_force(p_ij, d1, dd, params.mu1, params.mu2, params.softening_factor, mask)
    x_reach = dd if params.x_reach == "delta_d" else d2
    return lineup_force(p_ij, u, d1, d2, params.mu1, params.mu2, params.mu3, params.softening_factor, mask, x_reach)
