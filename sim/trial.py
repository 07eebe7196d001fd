"""What a trial is, the same for every engine: its setup, the robots' parameters, where they are
released, what is recorded each tick, and the outcome.

    setup = TrialSetup(seed=1, seconds=120)            # a fixed-duration run (`swarm sim`)
    setup = TrialSetup(seed=7, time_limit_s=60)        # a detection trial (the supervisor)

A trial ends after `seconds` of sim time when given; otherwise it is a detection trial: it waits
until the formation is established (swarmd.control.formations), then gives the swarm
`time_limit_s` to detect the plume, and judges that window by every rule of swarmd.rules (fused
eqs 3 and 6, per-robot eq 4, any-robot); `rule` names the one that decides
`detected_within_limit`. With `virtual_sources` and the stateless Gaussian plume, the recorded
formation is also scored against a grid of virtual sources around the release point (below). Both engines (sim/processes.py: agent
processes over Zenoh; sim/batch.py: arrays in one process) build the robots' control parameters
with `control_params`, release them with `release_region`, feed `TrialRecorder` every tick and
report `TrialRecorder.outcome`, so a trial means the same whichever engine ran it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from sim.config import WorldConfig
from swarmd.control import ControlParams, formations
from swarmd.control.formations import EstablishLimits, EstablishmentDetector
from swarmd.control.frames import cross_axis
from swarmd.control.metrics import formation_error
from swarmd.errors import ConfigError
from swarmd.law import SpacingLaw
from swarmd.rules import DetectionWindow, check_rule, check_s_th, decide_rates
from swarmd.science.coverage import DEFAULT_S_TH

#: seconds between the formation samples a virtual-source score averages over
VIRTUAL_SAMPLE_S = 5.0
#: the most virtual sources one trial is scored against
MAX_VIRTUAL_SOURCES = 20_000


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
    #: the rule of swarmd.rules that decides detected_within_limit ("fused", "per-robot", "any-robot")
    rule: str = "any-robot"
    #: the probability threshold S_th of the fused and per-robot rules
    s_th: float = DEFAULT_S_TH
    #: score the recorded formation against virtual sources (Gaussian plume, steady wind):
    #: {"anchor": [x, y], "upwind_m": [lo, hi], "crosswind_m": [lo, hi], "spacing_m": h}: a grid of
    #: sources at spacing h over that region of the wind frame around the anchor (the release point)
    virtual_sources: dict | None = None

    def check(self) -> None:
        formations.get(self.formation, "formation")
        self.rule = check_rule(self.rule, "rule")
        check_s_th(self.s_th, "s_th")
        if self.virtual_sources is not None:
            virtual_grid(self.virtual_sources, np.array([1.0, 0.0]))
        if self.initial_poses is not None:
            poses = np.asarray(self.initial_poses, dtype=float)
            if poses.ndim != 2 or poses.shape[1] != 3 or not np.all(np.isfinite(poses)):
                raise ConfigError("initial_poses", self.initial_poses, "must be finite [x, y, theta] rows")
        if self.seconds is not None and not (math.isfinite(self.seconds) and self.seconds > 0):
            raise ConfigError("seconds", self.seconds, "must be a finite number > 0")
        if not isinstance(self.trajectory_stride, int) or self.trajectory_stride < 1:
            raise ConfigError("trajectory_stride", self.trajectory_stride, "must be an integer >= 1")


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


def virtual_grid(spec: dict, wind_dir) -> tuple[np.ndarray, np.ndarray]:
    """(world positions (K, 2), wind-frame offsets (K, 2) [upwind, across]) of the virtual sources
    `spec` names (TrialSetup.virtual_sources): cell centres of a grid of side spacing_m over
    upwind_m x crosswind_m, relative to the anchor, in the frame of `wind_dir`."""
    try:
        anchor = np.asarray(spec["anchor"], dtype=float).reshape(2)
        up = [float(v) for v in spec["upwind_m"]]
        across = [float(v) for v in spec["crosswind_m"]]
        h = float(spec["spacing_m"])
    except (KeyError, TypeError, ValueError):
        raise ConfigError("virtual_sources", spec, "needs anchor [x, y], upwind_m, crosswind_m [lo, hi], spacing_m") from None
    if not (np.all(np.isfinite(anchor)) and len(up) == 2 and len(across) == 2 and up[0] < up[1]
            and across[0] < across[1] and math.isfinite(h) and h > 0 and all(map(math.isfinite, up + across))):
        raise ConfigError("virtual_sources", spec, "needs finite lo < hi ranges and spacing_m > 0")
    nu, nc = max(1, round((up[1] - up[0]) / h)), max(1, round((across[1] - across[0]) / h))
    if nu * nc > MAX_VIRTUAL_SOURCES:
        raise ConfigError("virtual_sources.spacing_m", h, f"gives {nu * nc} sources, more than {MAX_VIRTUAL_SOURCES}")
    du = (np.arange(nu) + 0.5) * (up[1] - up[0]) / nu + up[0]
    dc = (np.arange(nc) + 0.5) * (across[1] - across[0]) / nc + across[0]
    gu, gc = (a.ravel() for a in np.meshgrid(du, dc, indexing="ij"))
    e = np.asarray(wind_dir, dtype=float) / np.hypot(*wind_dir)
    n = cross_axis(e)
    return anchor - gu[:, None] * e + gc[:, None] * n, np.column_stack([gu, gc])


def score_virtual_sources(cfg: WorldConfig, spec: dict, samples: np.ndarray, window_ticks: int,
                          s_th: float) -> dict | None:
    """Score a recorded formation against virtual sources: for each source of the grid, the
    detection rate each robot would have had over the window (eq 2 of the stateless Gaussian plume
    at its sampled positions, averaged) and each rule's verdict on those rates; "any-robot" is the
    probability of at least one detection in `window_ticks` samples of every robot. Returns the
    share of sources each rule detects, or None where the plume is not the stateless Gaussian one
    under a steady wind (there the real source is all there is)."""
    if cfg.plume.model != "gaussian" or cfg.wind.meander_amplitude_rad > 0 or len(samples) == 0:
        return None
    from sim.plumes.gaussian import GaussianPlume

    wind = np.array([math.cos(cfg.wind.direction_rad), math.sin(cfg.wind.direction_rad)]) * cfg.wind.speed_mps
    sources, _offsets = virtual_grid(spec, wind / max(np.hypot(*wind), 1e-12) if np.any(wind) else [1.0, 0.0])
    plume = GaussianPlume.from_config(cfg.plume)
    xy = np.asarray(samples, dtype=float)  # (T, N, 2)
    t, n = xy.shape[:2]
    counts = {r: 0.0 for r in ("fused", "per-robot", "any-robot")}
    step = max(1, 200_000 // max(1, t * n))
    for k0 in range(0, len(sources), step):
        p = plume.detection_probability_from(sources[k0:k0 + step], xy.reshape(-1, 2), wind).reshape(-1, t, n)
        rates = p.mean(axis=1)  # (K, N)
        miss = np.log1p(-np.minimum(p, 1 - 1e-12)).mean(axis=1).sum(axis=1) * window_ticks
        counts["fused"] += float(decide_rates("fused", rates, s_th=s_th).sum())
        counts["per-robot"] += float(decide_rates("per-robot", rates, s_th=s_th).sum())
        counts["any-robot"] += float((-np.expm1(miss)).sum())
    k = len(sources)
    return {"sources": k, "spacing_m": float(spec["spacing_m"]), "samples": int(t),
            "rates": {r: c / k for r, c in counts.items()}}


class TrialRecorder:
    """Per-tick bookkeeping of one trial: trajectory, the formation's metric, establishment, the
    detection window of swarmd.rules, and the formation samples virtual sources are scored on.
    Both engines call `record` once per tick with what the robots observed (poses, gas, detection)
    at that tick and the commands applied."""

    def __init__(self, setup: TrialSetup, robot_ids: list[str], d1: float, wind_dir, dt: float):
        self.setup = setup
        self.robot_ids = list(robot_ids)
        self.d1 = float(d1)
        self.wind_dir = np.asarray(wind_dir, dtype=float)
        self.formation = formations.get(setup.formation)
        limits = EstablishLimits.from_mapping(setup.established)
        self.detector = EstablishmentDetector(setup.formation, d1, wind_dir, limits)
        self.rule = check_rule(setup.rule, "rule")
        self.window = DetectionWindow(len(self.robot_ids), setup.time_limit_s)
        self._rows: list[tuple] = []
        self.series: list[tuple[float, float]] = []
        self.first_detection: dict | None = None
        self.established_poses: np.ndarray | None = None
        self.samples: list[np.ndarray] = []  # robot positions in the window, every VIRTUAL_SAMPLE_S
        self.window_ticks = 0
        self.dt = float(dt)
        self.every = max(1, int(round(0.5 / dt)))  # formation metrics twice a second
        self.sample_every = max(1, int(round(VIRTUAL_SAMPLE_S / dt)))
        self.t = 0.0

    @property
    def t_est(self) -> float | None:
        return self.detector.established_at

    @property
    def success(self) -> bool:
        """The trial's rule on the window so far (final once the window is complete)."""
        return self.window.decisions(self.setup.s_th)[self.rule]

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
        if det.any() and self.first_detection is None:
            self.first_detection = {"t_s": float(t), "robot": self.robot_ids[int(np.argmax(det))]}
        present = np.all(np.isfinite(poses), axis=1)  # a robot lost mid-run reads NaN
        if tick % self.every == 0 and present.any():
            was = self.t_est
            self.detector.update(t, poses[present])
            m = self.detector.last_metrics
            self.series.append((float(t), float(m["error"])))
            if was is None and self.t_est is not None:
                self.window.open(self.t_est)
                self.established_poses = np.asarray(poses, dtype=float).copy()
        if self.window.inside(t):
            self.window.add(t, det, present)
            self.window_ticks += 1
            if setup.virtual_sources is not None and (self.window_ticks - 1) % self.sample_every == 0 and present.all():
                self.samples.append(np.asarray(poses[:, :2], dtype=float).copy())

    def finished(self, t: float) -> bool:
        setup = self.setup
        if setup.seconds is not None:
            return t >= setup.seconds - 1e-9
        if self.t_est is None:
            return t >= setup.max_formation_s
        if t >= self.t_est + setup.time_limit_s:
            return True
        # only "any-robot" can be decided before the window ends
        return setup.stop_on_success and self.rule == "any-robot" and self.window.any_detection

    def source_offset(self, cfg: WorldConfig) -> list[float] | None:
        """Where the source was relative to the formation when it was established: [upwind
        distance of the source from the robots' centroid, its offset across the wind (to the left
        of the wind)] (m), or None if the formation never was."""
        if self.established_poses is None:
            return None
        xy = self.established_poses[:, :2]
        xy = xy[np.all(np.isfinite(xy), axis=1)]
        if not len(xy):
            return None
        e = self.wind_dir / np.hypot(*self.wind_dir)
        d = np.asarray(cfg.plume.source_xy, dtype=float) - xy.mean(axis=0)
        return [float(-(d @ e)), float(d @ cross_axis(e))]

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
            "rule": self.rule,
            "rules": self.window.decisions(self.setup.s_th),
            "window": self.window.summary(self.setup.s_th),
            "window_complete": self.window.complete(max(self.t, float(sim_seconds))),
            "source_offset_m": self.source_offset(cfg),
            "virtual": (score_virtual_sources(cfg, self.setup.virtual_sources, np.array(self.samples),
                                              self.window_ticks, self.setup.s_th)
                        if self.setup.virtual_sources is not None
                        and self.window.complete(max(self.t, float(sim_seconds))) else None),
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
