"""The robot brain of section 3 for R robots in one call: eqs 10-21, pure and free of I/O.

    state = BrainState.initial(R)
    v, omega, state, diag = brain_step(params, law, state, pose, wind, neighbours, ranges, angles, dt)

Every input is an array over robots: pose (R, 3), wind (R, 2) (each robot's own anemometer,
world frame), ranges (R, M) with beam angles (M,) or (R, M) in the robot frame, dt (R,).
`neighbours` is an edge list: for each edge e, the robot it belongs to (`owner[e]`, ascending)
and the world position of one peer that robot knows (`position[e]`). The robots may belong to
one swarm or to many independent trials: the brain never looks across edges, so a batch of
trials is just more robots and more edges.

This is the only implementation of the control law. The per-robot `Controller` the swarmd agent
uses is this function with R = 1 and one edge per peer; the batch engine calls it once per tick
for every robot of every trial. Both sum a robot's neighbour forces in edge order with
np.bincount (a sequential sum from 0.0), and the agent's peer table and the batch engine both
order a robot's edges by peer id, so the two engines perform the same floating-point operations
in the same order (tests/sim/test_engine_parity.py checks it on whole trials).

Per robot, each period:
* wind (eq 10): the measured air velocity gives the wind frame; a calm (|U| <= calm_wind_mps) or
  unreadable wind keeps the last valid direction (world +x before any): the calm-wind memory;
* distances (eq 14): D1 = law(U) (or the fixed d1_m), D2, Delta_d;
* formation force: the formation's pair forces (eqs 11-13 for the line, the hyperball's for the
  baseline) from every peer within Delta_d, summed (eq 15);
* obstacle force (eq 16) from the laser ranges, up-wind goal (eq 17), total force (eq 18);
* heading and velocity control with its memory (eqs 19-21).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmd.control import formations
from swarmd.control.goal import upwind_force
from swarmd.control.motion import motion_step
from swarmd.control.obstacles import obstacle_force
from swarmd.control.params import ControlParams
from swarmd.law import SpacingLaw


@dataclass
class BrainState:
    """What a robot's brain remembers between periods, for R robots."""

    v_memory: np.ndarray  # (R, 2) the eq 21 velocity memory (world frame, m/s)
    wind_dir: np.ndarray  # (R, 2) the last valid unit wind direction (calm-wind memory)

    @classmethod
    def initial(cls, n: int) -> "BrainState":
        """A fresh brain: no velocity memory, wind direction world +x."""
        return cls(np.zeros((n, 2)), np.tile(np.array([1.0, 0.0]), (n, 1)))

    def select(self, index) -> "BrainState":
        """The state of a subset of the robots (index: an integer array or a boolean mask)."""
        return BrainState(self.v_memory[index].copy(), self.wind_dir[index].copy())

    def __len__(self) -> int:
        return len(self.v_memory)


@dataclass
class Neighbours:
    """Edges robot -> peer position. `owner` must be non-decreasing; within one owner, the peers
    come in a fixed order (by peer id), which fixes the order of the force sum."""

    owner: np.ndarray  # (E,) int
    position: np.ndarray  # (E, 2) world positions (m)

    @classmethod
    def of_one(cls, positions) -> "Neighbours":
        """The peers of a single robot (robot 0), positions (K, 2) in peer-id order."""
        pos = np.asarray(positions, dtype=float).reshape(-1, 2)
        return cls(np.zeros(len(pos), dtype=np.int64), pos)

    @classmethod
    def none(cls) -> "Neighbours":
        return cls(np.zeros(0, dtype=np.int64), np.zeros((0, 2)))


def control_dt(t, last_t, period: float) -> np.ndarray:
    """The control period each robot integrates over: its observation time minus the previous
    one (NaN: none yet), the nominal period when that is not a finite positive number, and never
    more than five periods (a robot that was held or stalled does not leap)."""
    t = np.asarray(t, dtype=float)
    last = np.asarray(last_t, dtype=float)
    dt = t - last
    dt = np.where(np.isfinite(dt) & (dt > 0), dt, period)
    return np.minimum(dt, 5 * period)


def sense_wind(wind, state: BrainState, calm_wind_mps: float):
    """(unit wind direction (R, 2), speed (R,), air velocity (R, 2)); updates the calm-wind memory.

    An unreadable (non-finite) wind reads as still air with the last direction."""
    w = np.asarray(wind, dtype=float).reshape(-1, 2)
    finite = np.all(np.isfinite(w), axis=1)
    w = np.where(finite[:, None], w, 0.0)
    speed = np.hypot(w[:, 0], w[:, 1])
    fresh = finite & (speed > calm_wind_mps)
    safe = np.where(fresh, speed, 1.0)
    u = np.where(fresh[:, None], w / safe[:, None], state.wind_dir)
    state.wind_dir = u.copy()
    return u, speed, w


def within_range(p_ij: np.ndarray, delta_d: np.ndarray) -> np.ndarray:
    """Neighbours that count: finite offsets with |p_ij| <= Delta_d (the detection range)."""
    dist = np.linalg.norm(np.asarray(p_ij, dtype=float), axis=-1)
    return np.isfinite(dist) & (dist <= delta_d)


def sum_per_robot(owner: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """(n, 2) sums of edge vectors (E, 2) per owner, each a sequential sum in edge order."""
    if len(owner) == 0:
        return np.zeros((n, 2))
    return np.stack([np.bincount(owner, weights=values[:, 0], minlength=n),
                     np.bincount(owner, weights=values[:, 1], minlength=n)], axis=-1)


def formation_force(params: ControlParams, u, d1, d2, dd, pose, neighbours: Neighbours):
    """(F_cr (R, 2), neighbours counted (R,)): the formation's pair forces from every peer within
    Delta_d, summed per robot (eq 15)."""
    n = len(pose)
    own = np.asarray(neighbours.owner, dtype=np.int64)
    if len(own) == 0:
        return np.zeros((n, 2)), np.zeros(n, dtype=np.int64)
    p_ij = pose[own, :2] - neighbours.position  # eqs 12-13: X_ij = x_i - x_j, Y_ij = y_i - y_j
    mask = within_range(p_ij, dd[own])
    safe_p = np.where(mask[:, None], p_ij, 1.0)  # keeps masked (maybe non-finite) edges out of the arithmetic
    formation = formations.get(params.formation)
    if formation.per_robot:  # the formation reads each robot's whole neighbourhood (its edges by owner)
        pair = formation.pair_forces(safe_p, u[own], d1[own], d2[own], dd[own], params, owner=own, mask=mask)
    else:
        pair = formation.pair_forces(safe_p, u[own], d1[own], d2[own], dd[own], params)
    pair = np.where(mask[:, None], pair, 0.0)
    counted = np.bincount(own, weights=mask.astype(float), minlength=n).astype(np.int64)
    return sum_per_robot(own, pair, n), counted


def brain_step(params: ControlParams, law: SpacingLaw, state: BrainState, pose, wind,
               neighbours: Neighbours, ranges, angles, dt):
    """One control period for R robots. Returns (v (R,), omega (R,), state, diag).

    `state` is updated in place and returned; `diag` holds per-robot arrays: wind_speed_mps,
    wind_dir, d1_m, d2_m, delta_d_m, n_neighbours, f_cr, f_obs, f_goal, f_total, theta_d, v_des.
    """
    p = params
    pose = np.asarray(pose, dtype=float).reshape(-1, 3)
    n = len(pose)
    theta = pose[:, 2]
    u, speed, w = sense_wind(wind, state, p.calm_wind_mps)
    d1, d2, dd = p.distances(speed, law)
    f_cr, counted = formation_force(p, u, d1, d2, dd, pose, neighbours)

    ranges = np.asarray(ranges, dtype=float).reshape(n, -1)
    beams = ranges.shape[1]
    c1 = p.c1 / max(1, beams) if p.obstacle_per_beam else p.c1
    f_obs = obstacle_force(ranges, angles, theta, c1, p.n_obs, p.robot_radius_m, p.obstacle_influence_m,
                           p.min_clearance_m)
    f_goal = upwind_force(f_cr, w, p.f_th, p.alpha, p.upwind)
    f_total = f_cr + f_obs + f_goal  # eq 18

    v_fwd, omega, theta_d, v_des, state.v_memory = motion_step(state.v_memory, f_total, theta,
                                                               np.asarray(dt, dtype=float), p)
    diag = {"wind_speed_mps": speed, "wind_dir": u, "d1_m": d1, "d2_m": d2, "delta_d_m": dd,
            "n_neighbours": counted, "f_cr": f_cr, "f_obs": f_obs, "f_goal": f_goal, "f_total": f_total,
            "theta_d": theta_d, "v_des": v_des}
    return v_fwd, omega, state, diag


def complete_graph(positions) -> Neighbours:
    """Every robot of one swarm as a peer of every other, in index order (edges i -> j != i)."""
    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    n = len(pos)
    i, j = np.nonzero(~np.eye(n, dtype=bool))
    return Neighbours(i.astype(np.int64), pos[j])


def swarm_formation_forces(positions, wind, params: ControlParams, law: SpacingLaw) -> np.ndarray:
    """F_cr on every robot of one swarm from positions (N, 2) and winds (N, 2) or (2,): what each
    robot's brain computes when it knows every other robot (for plots, checks and notebooks)."""
    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    n = len(pos)
    wind = np.broadcast_to(np.asarray(wind, dtype=float), (n, 2))
    u, speed, _w = sense_wind(wind, BrainState.initial(n), params.calm_wind_mps)
    d1, d2, dd = params.distances(speed, law)
    pose = np.column_stack([pos, np.zeros(n)])
    return formation_force(params, u, d1, d2, dd, pose, complete_graph(pos))[0]
