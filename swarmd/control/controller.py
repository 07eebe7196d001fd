"""The per-robot brain the agent calls every control period: `brain_step` with R = 1.

    ctrl = Controller(params, law)
    cmd, diag = ctrl.step(obs, neighbours, dt)

`neighbours` holds the world-frame positions (K, 2) of the other robots the agent knows, in peer-id
order; any beyond Delta_d or non-finite are ignored by the brain. The controller keeps the
brain's state (the eq 21 velocity memory and the calm-wind memory) between calls; `reset()`
forgets it (a new trial). Nothing here computes the law: see swarmd/control/brain.py.
"""

from __future__ import annotations

import math

import numpy as np

from swarmd.control.brain import BrainState, Neighbours, brain_step
from swarmd.control.params import ControlParams
from swarmd.driver import Command, Observation
from swarmd.errors import ConfigError
from swarmd.law import SpacingLaw


def _vec(a) -> list[float]:
    return [float(a[0]), float(a[1])]


class Controller:
    """Wind-biased potential-field controller of one robot (a thin wrapper of the batched brain)."""

    def __init__(self, params: ControlParams, law: SpacingLaw):
        if not isinstance(params, ControlParams):
            raise ConfigError("params", type(params).__name__, "must be a ControlParams")
        params.check_law(law)
        self.params = params
        self.law = law
        self.reset()

    def reset(self) -> None:
        """Forget the eq 21 velocity memory and the last wind direction (a new trial)."""
        self.state = BrainState.initial(1)

    def distances(self, wind_speed: float) -> tuple[float, float, float]:
        """(D1, D2, Delta_d) in metres for a wind speed, with this controller's law."""
        return self.params.distances(wind_speed, self.law)

    def delta_d_m(self, wind_speed: float) -> float:
        """The neighbourhood range the agent should filter peers by."""
        return self.distances(wind_speed)[2]

    @staticmethod
    def _neighbours(neighbours) -> np.ndarray:
        if neighbours is None:
            return np.zeros((0, 2))
        nb = np.asarray(neighbours, dtype=float)
        if nb.size == 0:
            return np.zeros((0, 2))
        if nb.ndim != 2 or nb.shape[1] != 2:
            raise ConfigError("neighbours", nb.shape, "must be a (K, 2) array of positions")
        return nb

    def step(self, obs: Observation, neighbours: np.ndarray, dt: float) -> tuple[Command, dict]:
        """One control period: observation + neighbour positions -> Command and diagnostics."""
        if isinstance(dt, bool) or not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ConfigError("dt", dt, "must be a finite number of seconds > 0")
        pose = np.asarray(obs.pose, dtype=float).reshape(-1)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ConfigError("obs.pose", obs.pose, "must be a finite [x, y, theta]")
        wind = np.asarray(obs.wind, dtype=float).reshape(-1)
        if wind.shape != (2,):
            wind = np.full(2, np.nan)  # unreadable: the brain keeps the last direction
        ranges = np.asarray(obs.ranges, dtype=float).reshape(-1)
        angles = np.asarray(obs.range_angles, dtype=float).reshape(-1)
        if ranges.shape != angles.shape:
            raise ConfigError("obs.ranges", ranges.shape, f"beam count differs from range_angles {angles.shape}")
        v, omega, self.state, d = brain_step(
            self.params, self.law, self.state, pose[None], wind[None],
            Neighbours.of_one(self._neighbours(neighbours)), ranges[None], angles, np.array([float(dt)]))
        cmd = Command(v=float(v[0]), omega=float(omega[0]))
        diag = {
            "wind_speed_mps": float(d["wind_speed_mps"][0]),
            "wind_dir": _vec(d["wind_dir"][0]),
            "d1_m": float(d["d1_m"][0]),
            "d2_m": float(d["d2_m"][0]),
            "delta_d_m": float(d["delta_d_m"][0]),
            "n_neighbours": int(d["n_neighbours"][0]),
            "f_cr": _vec(d["f_cr"][0]),
            "f_obs": _vec(d["f_obs"][0]),
            "f_goal": _vec(d["f_goal"][0]),
            "f_total": _vec(d["f_total"][0]),
            "f_cr_norm": float(np.linalg.norm(d["f_cr"][0])),
            "theta_d": float(d["theta_d"][0]),
            "v_des": _vec(d["v_des"][0]),
        }
        return cmd, diag
