"""What a trial is, the same for every engine: its setup, the robots' parameters, where they are
released, what is recorded each tick, and the outcome.

    setup = TrialSetup(seed=1, seconds=120)            # a fixed-duration run (`swarm sim`)
    setup = TrialSetup(seed=7, time_limit_s=60)        # a detection trial (the supervisor)

A trial ends after `seconds` of sim time when given; otherwise it is a detection trial: it waits
until the formation is established (the formation's own rule, swarmd.control.formations), then
gives the swarm `time_limit_s` to detect the plume. Both engines (sim/processes.py: agent
processes over Zenoh; sim/batch.py: arrays in one process) build the robots' control parameters
with `control_params`, release them with `release_region`, feed `TrialRecorder` every tick and
report `TrialRecorder.outcome`, so a trial means the same whichever engine ran it.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, field

import numpy as np

from sim.config import WorldConfig
from swarmd.control import ControlParams, formations
from swarmd.control.formations import EstablishLimits, EstablishmentDetector
from swarmd.control.metrics import formation_error
from swarmd.errors import ConfigError
from swarmd.law import SpacingLaw



@dataclass
class TrialSetup:
    seed: int = 0
    formation: str = "line"  # a name in swarmd.control.formations
    d1_m: float | None = None  # None: the spacing law at the trial's wind speed
    world: dict = field(default_factory=dict)  # overrides merged into the swarm's WorldConfig
    release_region: tuple[float, float, float, float] | None = None  # (xmin, xmax, ymin, ymax)
    #: or the robots' starting poses [x, y, theta], one per robot in id order (no random release)
    initial_poses: list | None = None
    min_separation_m: float = 0.3
    upwind: bool = False  # the eq 17 up-wind sweep
    seconds: float | None = None  # fixed duration (s of sim time); None = a detection trial
    time_limit_s: float = 60.0  # detection trial: time allowed after the formation is established
    max_formation_s: float = 600.0  # detection trial: give up waiting for the formation after this
    stop_on_success: bool = True  # detection trial: end as soon as the trial has succeeded
    record_trajectory: bool = True
    #: keep every n-th tick of the trajectory (1 = all; thousands of robots want more)
    trajectory_stride: int = 1
    control: dict = field(default_factory=dict)  # extra ControlParams fields for this trial
    #: when the formation counts as established (EstablishLimits fields)
    established: dict = field(default_factory=dict)

    def check(self) -> None:
        formations.get(self.formation, "formation")
        if self.initial_poses is not None:
            poses = np.asarray(self.initial_poses, dtype=float)
            if poses.ndim != 2 or poses.shape[1] != 3 or not np.all(np.isfinite(poses)):
                raise ConfigError("initial_poses", self.initial_poses, "must be finite [x, y, theta] rows")
        if self.seconds is not None and not (math.isfinite(self.seconds) and self.seconds > 0):
            raise ConfigError("seconds", self.seconds, "must be a finite number > 0")
        if not isinstance(self.trajectory_stride, int) or self.trajectory_stride < 1:
            raise ConfigError("trajectory_stride", self.trajectory_stride, "must be an integer >= 1")


def deep_merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in (over or {}).items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def trial_params(setup: TrialSetup, cfg: WorldConfig) -> dict:
    """The control-parameter changes a trial sends every robot (the agents' `reset` message):
    the trial's formation, D1 and sweep, the body's limits, and the trial's extra fields."""
    return {"formation": setup.formation, "d1_m": setup.d1_m, "upwind": bool(setup.upwind),
            "robot_radius_m": cfg.robot.radius_m, "v_max_mps": cfg.robot.v_max_mps,
            "omega_max_rps": cfg.robot.omega_max_rps, **setup.control}


def control_params(base_control: dict, setup: TrialSetup, cfg: WorldConfig, law: SpacingLaw) -> ControlParams:
    """The ControlParams a robot runs a trial with: its config's [control] table updated by the
    trial's parameters, exactly as the agent merges a `reset` message."""
    params = ControlParams.from_dict({**dict(base_control), **trial_params(setup, cfg)}, origin="control")
    params.check_law(law)
    return params


def place_robots(world, setup: TrialSetup, robot_ids: list[str], region) -> None:
    """Put a trial's robots in the world (a World or a BatchWorld): at the setup's initial poses,
    or at random in `region` (one region, or one per trial of a BatchWorld)."""
    if setup.initial_poses is not None:
        poses = np.asarray(setup.initial_poses, dtype=float)
        if len(poses) != len(robot_ids):
            raise ConfigError("initial_poses", len(poses), f"gives poses for {len(poses)} robots, the run has {len(robot_ids)}")
        for rid, pose in zip(robot_ids, poses):
            world.add_robot(rid, pose)
    else:
        world.random_release(robot_ids, region, setup.min_separation_m)


def cell_size(control: dict, cfg: WorldConfig, law: SpacingLaw, cell_m: float | None = None) -> float:
    """The swarm's cell grid (swarmd/scope.py), the same for both engines: `cell_m` when given,
    else Delta_d at the world's wind with the swarm's control parameters (a trial whose Delta_d
    is larger only subscribes more cells)."""
    from swarmd.scope import check_cell_size

    params = ControlParams.from_dict(dict(control), origin="control")
    if cell_m is not None:
        return check_cell_size(cell_m, params.delta_d_min_m, "cell_m")
    return float(params.distances(float(cfg.wind.speed_mps), law)[2])


def scoped_deliveries(xy: np.ndarray, groups: np.ndarray, reach: np.ndarray, cell_m: float) -> np.ndarray:
    """For robots at xy (R, 2) of trials `groups` (R,), how many other robots of the same trial
    stand in the cells within `reach` (R,) of each (swarmd.scope.cells_within): the states Zenoh
    would deliver each one under scoped subscriptions (without the hysteresis)."""
    cx = np.floor(xy[:, 0] / cell_m).astype(np.int64)
    cy = np.floor(xy[:, 1] / cell_m).astype(np.int64)
    big = np.int64(1 << 21)
    key = (groups.astype(np.int64) * big + (cx + big // 2)) * big + (cy + big // 2)
    uniq, counts = np.unique(key, return_counts=True)
    x0 = np.floor((xy[:, 0] - reach) / cell_m).astype(np.int64)
    x1 = np.floor((xy[:, 0] + reach) / cell_m).astype(np.int64)
    y0 = np.floor((xy[:, 1] - reach) / cell_m).astype(np.int64)
    y1 = np.floor((xy[:, 1] + reach) / cell_m).astype(np.int64)
    out = np.zeros(len(xy), dtype=np.int64)
    for dx in range(int((x1 - x0).max()) + 1 if len(xy) else 0):
        for dy in range(int((y1 - y0).max()) + 1):
            ok = (x0 + dx <= x1) & (y0 + dy <= y1)
            k = (groups.astype(np.int64) * big + (x0 + dx + big // 2)) * big + (y0 + dy + big // 2)
            at = np.clip(np.searchsorted(uniq, k), 0, len(uniq) - 1)
            out += np.where(ok & (uniq[at] == k), counts[at], 0)
    return out - 1  # not itself


def wind_direction(cfg: WorldConfig) -> np.ndarray:
    """Unit vector of the configured (mean) wind direction."""
    th = float(cfg.wind.direction_rad)
    return np.array([math.cos(th), math.sin(th)])


def nominal_d1(setup: TrialSetup, cfg: WorldConfig, law: SpacingLaw) -> float:
    """The trial's D1: the fixed value, or the law at the configured wind speed."""
    if setup.d1_m is not None:
        return float(setup.d1_m)
    return float(law.d1(min(max(float(cfg.wind.speed_mps), law.wind_min_mps), law.wind_max_mps)))


def _distance_to_wall(cfg: WorldConfig, origin, direction) -> float:
    """How far from `origin` along `direction` the arena's rectangle ends."""
    w, h = cfg.arena.width_m, cfg.arena.height_m
    ts = []
    for o, d, hi in ((origin[0], direction[0], w), (origin[1], direction[1], h)):
        if d > 1e-12:
            ts.append((hi - o) / d)
        elif d < -1e-12:
            ts.append(-o / d)
    return max(0.0, min(ts)) if ts else 0.0


def release_region(cfg: WorldConfig, n: int) -> tuple[float, float, float, float]:
    """The default release region: a compact square of side max(0.8, 0.4 sqrt(n)) m (room for n
    robots 0.3 m apart), centred on the plume's axis, 40% of the way from the source to the wall
    downwind of it, along the configured wind direction. Compact matters: eqs 12-13 act only
    within D2, so robots released farther apart than that never feel each other."""
    src = np.asarray(cfg.plume.source_xy, dtype=float)
    e = wind_direction(cfg)
    side = max(0.8, 0.4 * math.sqrt(n))
    centre = src + 0.4 * _distance_to_wall(cfg, src, e) * e
    w, h = cfg.arena.width_m, cfg.arena.height_m
    half = side / 2 + 0.3
    cx = min(max(centre[0], half), w - half) if w > 2 * half else w / 2
    cy = min(max(centre[1], half), h - half) if h > 2 * half else h / 2
    s = min(side, w - 0.6, h - 0.6) / 2
    return (cx - s, cx + s, cy - s, cy + s)


class TrialRecorder:
    """Per-tick bookkeeping of one trial: trajectory, the formation's metric, establishment and
    detections. Both engines call `record` once per tick with what the robots observed (poses,
    gas, detection) at that tick and the commands applied."""

    def __init__(self, setup: TrialSetup, robot_ids: list[str], d1: float, wind_dir, dt: float):
        self.setup = setup
        self.robot_ids = list(robot_ids)
        self.d1 = float(d1)
        self.wind_dir = np.asarray(wind_dir, dtype=float)
        self.formation = formations.get(setup.formation)
        limits = EstablishLimits.from_mapping(setup.established)
        self.detector = EstablishmentDetector(setup.formation, d1, wind_dir, limits)
        self._rows: list[tuple] = []
        self.series: list[tuple[float, float]] = []
        self.first_detection: dict | None = None
        self.success = False
        self.every = max(1, int(round(0.5 / dt)))  # formation metrics twice a second
        self.t = 0.0

    @property
    def t_est(self) -> float | None:
        return self.detector.established_at

    def record(self, tick: int, t: float, poses: np.ndarray, gas: np.ndarray, detection: np.ndarray,
               commands: np.ndarray | None) -> None:
        """poses (N, 3), gas (N,), detection (N,) observed at `tick` (time t); commands (N, 2)."""
        setup = self.setup
        self.t = float(t)
        if setup.record_trajectory and tick % setup.trajectory_stride == 0:
            cmd = np.zeros((len(poses), 2)) if commands is None else commands
            self._rows.append((tick, float(t), poses.copy(), np.asarray(cmd, dtype=float).copy(),
                               np.asarray(gas, dtype=float).copy(), np.asarray(detection, dtype=bool).copy()))
        det = np.asarray(detection, dtype=bool)
        if det.any():
            if self.first_detection is None:
                self.first_detection = {"t_s": float(t), "robot": self.robot_ids[int(np.argmax(det))]}
            if self.t_est is not None and t <= self.t_est + setup.time_limit_s:
                self.success = True
        present = np.all(np.isfinite(poses), axis=1)  # a robot lost mid-run reads NaN
        if tick % self.every == 0 and present.any():
            was = self.t_est
            self.detector.update(t, poses[present, :2])
            m = self.detector.last_metrics
            self.series.append((float(t), float(m["error"])))
            if was is None and self.t_est is not None and det.any() and t <= self.t_est + setup.time_limit_s:
                self.success = True

    def finished(self, t: float) -> bool:
        setup = self.setup
        if setup.seconds is not None:
            return t >= setup.seconds - 1e-9
        if self.t_est is None:
            return t >= setup.max_formation_s
        return t >= self.t_est + setup.time_limit_s or (self.success and setup.stop_on_success)

    def trajectory(self) -> list[tuple]:
        """Rows (swarmd.trajectory.TRAJECTORY_COLUMNS) in tick order, robots in id order."""
        out = []
        for tick, t, poses, cmd, gas, det in self._rows:
            for k, rid in enumerate(self.robot_ids):
                if not np.isfinite(poses[k, 0]):
                    continue
                out.append((tick, t, rid, float(poses[k, 0]), float(poses[k, 1]), float(poses[k, 2]),
                            float(cmd[k, 0]), float(cmd[k, 1]), float(gas[k]), int(det[k])))
        return out

    def outcome(self, *, engine: str, cfg: WorldConfig, final_poses: np.ndarray, region, trial_id: str,
                sim_seconds: float, ticks: int, wall0: float, collisions: dict, drops: int = 0,
                late_ticks: int = 0, lost: list | None = None, faults: list | None = None,
                events: list | None = None, world=None) -> dict:
        """The trial's outcome (the fields docs/protocol.md lists for summary.json and the
        supervisor stores)."""
        ids = self.robot_ids
        final = np.asarray(final_poses, dtype=float).reshape(-1, 3)
        final_metrics = self.formation.metric(final[:, :2], self.wind_dir, self.d1) if len(final) else None
        line_metrics = formation_error(final[:, :2], self.wind_dir, self.d1) if len(final) else None
        return {
            "trial": trial_id,
            "engine": engine,
            "seed": self.setup.seed,
            "robots": len(ids),
            "robot_ids": list(ids),
            "formation": self.setup.formation,
            "d1_m": self.d1,
            "wind": {"speed_mps": float(cfg.wind.speed_mps), "direction_rad": float(cfg.wind.direction_rad)},
            "release_region": list(region) if region is not None else None,
            "established": self.t_est is not None,
            "time_to_formation_s": self.t_est,
            "first_detection": self.first_detection,
            "detected_within_limit": bool(self.success),
            "formation_error": line_metrics,
            "formation_metric": final_metrics,
            "formation_metric_label": self.formation.metric_label,
            "formation_error_series": list(self.series),
            "collisions": int(collisions.get("collisions_robot", 0) + collisions.get("collisions_obstacle", 0)),
            "collisions_detail": {k: int(v) for k, v in collisions.items()},
            "dropped_messages": int(drops),
            "late_ticks": int(late_ticks),
            "lost_robots": list(lost or []),
            "faults": list(faults or []),
            "final_poses": [[float(x) for x in p] for p in final],
            "sim_seconds": float(sim_seconds),
            "ticks": int(ticks),
            "wall_seconds": time.monotonic() - wall0,
            "trajectory": self.trajectory(),
            "events": list(events or []),
            "world": world,
        }
