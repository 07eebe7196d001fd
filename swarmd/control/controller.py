"""The per-robot brain the agent calls every control period (eqs 10-21 glued together).

    ctrl = Controller(params, law)
    cmd, diag = ctrl.step(obs, neighbours, dt)

`neighbours` holds the world-frame positions (K, 2) of the other robots; any beyond Delta_d or
non-finite are ignored. The controller keeps two pieces of state: the eq 21 velocity memory and
the last valid wind direction. With a calm (|U| <= calm_wind_mps) or unreadable wind it keeps
the last valid direction (world +x before any) and computes D1 at the law's lowest fitted wind.
"""

from __future__ import annotations

import math

import numpy as np

from swarmd.driver import Command, Observation
from swarmd.control.goal import upwind_force
from swarmd.control.hyperball import hyperball_force
from swarmd.control.lineup import lineup_force, neighbour_mask
from swarmd.control.motion import motion_step
from swarmd.control.obstacles import obstacle_force
from swarmd.control.params import ControlParams
from swarmd.errors import ConfigError
from swarmd.law import SpacingLaw


def _vec(a) -> list[float]:
    return [float(a[0]), float(a[1])]


class Controller:
    """Wind-biased potential-field controller of one robot (stateful wrapper of the pure laws)."""

    def __init__(self, params: ControlParams, law: SpacingLaw):
        if not isinstance(params, ControlParams):
            raise ConfigError("params", type(params).__name__, "must be a ControlParams")
        params.check_law(law)
        self.params = params
        self.law = law
        self.reset()

    def reset(self) -> None:
        """Forget the eq 21 velocity memory and the last wind direction (a new trial)."""
        self._v = np.zeros(2)
        self._wind_dir = np.array([1.0, 0.0])

    def distances(self, wind_speed: float) -> tuple[float, float, float]:
        """(D1, D2, Delta_d) in metres for a wind speed, with this controller's law."""
        return self.params.distances(wind_speed, self.law)

    def delta_d_m(self, wind_speed: float) -> float:
        """The neighbourhood range the agent should filter peers by."""
        return self.distances(wind_speed)[2]

    def _wind(self, wind) -> tuple[np.ndarray, float, np.ndarray]:
        w = np.asarray(wind, dtype=float).reshape(-1)
        if w.shape != (2,) or not np.all(np.isfinite(w)):
            return self._wind_dir.copy(), 0.0, np.zeros(2)
        speed = float(math.hypot(w[0], w[1]))
        if speed > self.params.calm_wind_mps:
            self._wind_dir = w / speed
        return self._wind_dir.copy(), speed, w

    @staticmethod
    def _neighbours(neighbours) -> np.ndarray:
        if neighbours is None:
            return np.zeros((0, 2))
        nb = np.asarray(neighbours, dtype=float)
        if nb.size == 0:
            return np.zeros((0, 2))
        if nb.ndim != 2 or nb.shape[1] != 2:
            raise ConfigError("neighbours", nb.shape, "must be a (K, 2) array of positions")
        return nb[np.all(np.isfinite(nb), axis=1)]

    def step(self, obs: Observation, neighbours: np.ndarray, dt: float) -> tuple[Command, dict]:
        """One control period: observation + neighbour positions -> Command and diagnostics."""
        p = self.params
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ConfigError("dt", dt, "must be a finite number of seconds > 0")
        pose = np.asarray(obs.pose, dtype=float).reshape(-1)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ConfigError("obs.pose", obs.pose, "must be a finite [x, y, theta]")
        theta = float(pose[2])
        u, speed, wind = self._wind(obs.wind)
        d1, d2, dd = p.distances(speed, self.law)

        nb = self._neighbours(neighbours)
        p_ij = pose[:2] - nb  # eq 12-13: X_ij = x_i - x_j, Y_ij = y_i - y_j
        mask = neighbour_mask(p_ij, dd)
        if p.formation == "hyperball":
            # attraction reaches the whole neighbourhood (Gazi & Passino), not just D2
            f_cr = hyperball_force(p_ij, d1, dd, p.mu1, p.mu2, p.softening_factor, mask)
        else:
            x_reach = dd if p.x_reach == "delta_d" else d2
            f_cr = lineup_force(p_ij, u, d1, d2, p.mu1, p.mu2, p.mu3, p.softening_factor, mask, x_reach)

        ranges = np.asarray(obs.ranges, dtype=float).reshape(-1)
        angles = np.asarray(obs.range_angles, dtype=float).reshape(-1)
        if ranges.shape != angles.shape:
            raise ConfigError("obs.ranges", ranges.shape, f"beam count differs from range_angles {angles.shape}")
        c1 = p.c1 / max(1, ranges.size) if p.obstacle_per_beam else p.c1
        f_obs = obstacle_force(
            ranges, angles, theta, c1, p.n_obs, p.robot_radius_m, p.obstacle_influence_m, p.min_clearance_m
        )
        f_goal = upwind_force(f_cr, wind, p.f_th, p.alpha, p.upwind)
        f_total = f_cr + f_obs + f_goal  # eq 18

        v_fwd, omega, theta_d, v_des, self._v = motion_step(self._v, f_total, theta, float(dt), p)
        cmd = Command(v=float(v_fwd), omega=float(omega))
        diag = {
            "wind_speed_mps": speed,
            "wind_dir": _vec(u),
            "d1_m": float(d1),
            "d2_m": float(d2),
            "delta_d_m": float(dd),
            "n_neighbours": int(mask.sum()),
            "f_cr": _vec(f_cr),
            "f_obs": _vec(f_obs),
            "f_goal": _vec(f_goal),
            "f_total": _vec(f_total),
            "f_cr_norm": float(np.linalg.norm(f_cr)),
            "theta_d": float(theta_d),
            "v_des": _vec(v_des),
        }
        return cmd, diag
