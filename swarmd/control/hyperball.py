"""The isotropic "hyperball" formation, the baseline of section 4.1.4 (after Gazi & Passino 2004).

The same spring-like law as eq 12 but on the full distance |p_ij| instead of the cross-wind
component: repulsion (mu1) inside D1, attraction (mu2) between D1 and the outer radius, zero
beyond, along the unit vector from j to i, with the same 1/|p_ij|^2 weight. The controller passes
Delta_d as the outer radius: Gazi & Passino's attraction acts on every neighbour, and with D2 a
robot released beyond 1.5 D1 of the others would never join them. The wind plays no part, so the swarm
packs into a 2-D cluster with neighbour distances near D1 rather than a line.
"""

from __future__ import annotations

import numpy as np

from swarmd.control.lineup import inverse_square


def hyperball_pair_forces(p_ij, d1, d2, mu1, mu2, softening=0.1, mask=None) -> np.ndarray:
    """Force of each neighbour j on robot i, world frame (..., K, 2)."""
    p_ij = np.asarray(p_ij, dtype=float)
    d1 = np.asarray(d1, dtype=float)[..., None]
    d2 = np.asarray(d2, dtype=float)[..., None]
    dist = np.linalg.norm(p_ij, axis=-1)
    w = inverse_square(dist * dist, d1, softening)
    gain = np.where(dist < d1, mu1, np.where(dist < d2, mu2, 0.0))
    coef = -gain * (dist - d1) * w
    if mask is not None:
        coef = np.where(np.asarray(mask, dtype=bool), coef, 0.0)
    safe = np.where(dist > 0, dist, 1.0)
    # Coincident robots: a deterministic push along world +x (bounded by the softening).
    unit = np.where((dist > 0)[..., None], p_ij / safe[..., None], np.array([1.0, 0.0]))
    return coef[..., None] * unit


def hyperball_force(p_ij, d1, d2, mu1, mu2, softening=0.1, mask=None) -> np.ndarray:
    """Total hyperball force on robot i (..., 2): the sum over neighbours, as eq 15."""
    return hyperball_pair_forces(p_ij, d1, d2, mu1, mu2, softening, mask).sum(axis=-2)
