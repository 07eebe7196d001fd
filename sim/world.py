"""The simulated world: arena, wind, plume, robots and their sensors, stepped in lockstep.

One `World` holds every robot's true state in arrays ordered like `robot_ids` (sorted). A tick
(`step`) applies the commands with speed and acceleration limits, prevents collisions, advances
wind and plume, and updates the sensors; `observe` then reads one robot's sensors and never
changes the state, so calling it any number of times gives the same answer.

Randomness (Gymnasium style: the world owns its generators). One SeedSequence(seed) is split
into named streams: release positions, wind meander, plume; every robot gets its own stream keyed
by (seed, robot id) for its sensor noise and odour-patch draws. Adding a robot therefore never
perturbs the plume or another robot's readings, and one seed with one command sequence gives
bit-identical observations.

Collisions. A robot's move is blocked (it keeps its old position, takes the new heading, and its
speed drops to 0) when its new disc would overlap an obstacle or another robot's new disc; moves
are reverted until no overlap is left, which always ends because the old state had none. A
contact is counted once when it starts: per robot for obstacles, per pair for robots.
"""

from __future__ import annotations

import bisect
import hashlib
import math

import numpy as np

from swarmd.driver import STOP, Command, Observation
from sim.arena import Arena
from sim.config import WorldConfig
from sim.kinematics import integrate, limit_speeds, wrap_angle
from sim.plumes import make_plume
from sim.sensors import Anemometer, GasSensors, Laser, PoseSensor
from sim.wind import Wind
from swarmd.errors import ConfigError

_RELEASE_ATTEMPTS = 20_000


def _robot_key(robot_id: str) -> list[int]:
    """Four 32-bit words from the id, so each robot's stream depends on its name only."""
    digest = hashlib.sha256(robot_id.encode("utf-8")).digest()
    return [int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4)]


class _RobotNoise:
    """A robot's own generator and the draws for its current tick."""

    def __init__(self, seed: int, robot_id: str, beams: int, laser_noise: bool):
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, *_robot_key(robot_id)]))
        self.beams = beams
        self.laser_noise = laser_noise
        self.draw()

    def draw(self) -> None:
        """Draws for one tick, in a fixed order: patch, gas, anemometer (2), pose (3), laser."""
        rng = self.rng
        self.patch_uniform = float(rng.random())
        self.gas_normal = float(rng.standard_normal())
        self.wind_normals = rng.standard_normal(2)
        self.pose_normals = rng.standard_normal(3)
        self.laser_normals = rng.standard_normal(self.beams) if self.laser_noise else None


class World:
    """The lockstep world the sim server steps; see docs/world.md for the full contract."""

    def __init__(self, cfg: WorldConfig | dict, seed: int = 0):
        self.cfg = WorldConfig.model_validate(cfg)
        self.dt = float(self.cfg.dt)
        self.arena = Arena.from_config(self.cfg.arena)
        bounds = (0.0, self.arena.width, 0.0, self.arena.height)
        self.plume = make_plume(self.cfg.plume, bounds)
        if self.arena.inside_obstacle(self.plume.source_xy[None])[0]:
            raise ConfigError("plume.source_xy", self.plume.source_xy.tolist(),
                              "the source is outside the arena or inside an obstacle")
        self.wind = Wind.from_config(self.cfg.wind)
        if self.cfg.wind.source == "plume" and self.plume.wind_at(np.zeros((1, 2))) is None:
            raise ConfigError("wind.source", "plume", "the plume model carries no wind grids")
        self.radius = float(self.cfg.robot.radius_m)
        self.laser = Laser.from_config(self.cfg.laser)
        self.anemometer = Anemometer(self.cfg.anemometer.noise_std_mps)
        self.pose_sensor = PoseSensor(self.cfg.pose.noise_std_m, self.cfg.pose.noise_std_rad)
        self.reset(seed)

    # ------------------------------------------------------------------ lifecycle

    def reset(self, seed: int) -> None:
        """The same world at t = 0 with fresh random streams; all robots removed."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError("seed", seed, "must be an integer >= 0")
        self.seed = int(seed)
        release_ss, wind_ss, plume_ss = np.random.SeedSequence(self.seed).spawn(3)
        self._release_rng = np.random.default_rng(release_ss)
        self.wind.reset(np.random.default_rng(wind_ss))
        self.plume.reset(np.random.default_rng(plume_ss))
        self.t = 0.0
        self.tick = 0
        self._ids: list[str] = []
        self._poses = np.zeros((0, 3))
        self._vel = np.zeros((0, 2))
        self._blocked = np.zeros(0, dtype=bool)
        self._touching_obstacle = np.zeros(0, dtype=bool)
        self._touching_pairs: set[tuple[str, str]] = set()
        self._noise: dict[str, _RobotNoise] = {}
        self._true_c = np.zeros(0)
        self.gas = GasSensors(self.cfg.gas.tau_s, self.cfg.gas.noise_std,
                              self.cfg.gas_threshold(), self.cfg.gas_release_level())
        self._scan_cache: dict[str, tuple[int, np.ndarray]] = {}
        self.stats = {"collisions_robot": 0, "collisions_obstacle": 0}
        self._orient_plume()

    @property
    def robot_ids(self) -> list[str]:
        return list(self._ids)

    def poses(self) -> dict[str, np.ndarray]:
        """True pose [x, y, theta] of every robot."""
        return {rid: self._poses[i].copy() for i, rid in enumerate(self._ids)}

    def detections(self) -> dict[str, bool]:
        """Each robot's current gas detection flag (what observe() would report)."""
        return {rid: bool(self.gas.detected[i]) for i, rid in enumerate(self._ids)}

    def add_robot(self, robot_id: str, pose=(0.0, 0.0, 0.0)) -> None:
        """Place a new robot; its disc must be free of obstacles and of other robots."""
        if not isinstance(robot_id, str) or not robot_id:
            raise ConfigError("robot_id", robot_id, "must be a non-empty string")
        if robot_id in self._ids:
            raise ConfigError("robot_id", robot_id, "already in the world")
        p = self._check_pose(pose)
        self._check_free(robot_id, p[:2], self._poses[:, :2])
        self._add_unchecked(robot_id, p)
        self._true_c[self._index(robot_id)] = float(self.plume.concentration(p[None, :2])[0])
        self._scan_cache.clear()

    def remove_robot(self, robot_id: str) -> None:
        i = self._index(robot_id)
        del self._ids[i]
        self._poses = np.delete(self._poses, i, axis=0)
        self._vel = np.delete(self._vel, i, axis=0)
        self._blocked = np.delete(self._blocked, i)
        self._touching_obstacle = np.delete(self._touching_obstacle, i)
        self._true_c = np.delete(self._true_c, i)
        self.gas.remove(i)
        del self._noise[robot_id]
        self._touching_pairs = {p for p in self._touching_pairs if robot_id not in p}
        self._scan_cache.clear()

    def random_release(self, robot_ids: list[str], region=None, min_separation_m: float = 0.5) -> None:
        """Place robots (adding any not yet in the world) at random, collision-free positions.

        Positions are uniform in region (xmin, xmax, ymin, ymax), default the whole arena, at least
        min_separation_m apart centre to centre (and never overlapping), clear of obstacles;
        headings are uniform. Robots are placed in the given order from the release stream.
        """
        region = self._check_region(region)
        sep = float(min_separation_m)
        if not (math.isfinite(sep) and sep >= 0):
            raise ConfigError("min_separation_m", min_separation_m, "must be a finite number >= 0")
        sep = max(sep, 2.0 * self.radius)
        ids = list(robot_ids)
        if len(set(ids)) != len(ids):
            raise ConfigError("robot_ids", ids, "contains duplicates")
        moving = set(ids)
        fixed = np.array([self._poses[i, :2] for i, r in enumerate(self._ids) if r not in moving]).reshape(-1, 2)
        xmin, xmax, ymin, ymax = region
        placed: list[np.ndarray] = []
        rng = self._release_rng
        for rid in ids:
            for _ in range(_RELEASE_ATTEMPTS):
                xy = np.array([rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)])
                heading = float(rng.uniform(-math.pi, math.pi))
                others = np.vstack([fixed, *placed]) if placed else fixed
                if len(others) and (((others - xy) ** 2).sum(1) < sep * sep).any():
                    continue
                if self.arena.clearance(xy[None], self.radius)[0] < 0:
                    continue
                placed.append(xy[None])
                break
            else:
                raise ConfigError("region", list(region),
                                  f"cannot place {len(ids)} robots {sep} m apart clear of obstacles")
            if rid in self._ids:
                self._poses[self._index(rid)] = [xy[0], xy[1], heading]
                self._vel[self._index(rid)] = 0.0
            else:
                self._add_unchecked(rid, np.array([xy[0], xy[1], heading]))
        self._touching_obstacle[:] = False
        self._touching_pairs.clear()
        self._true_c = self.plume.concentration(self._poses[:, :2]) if self._ids else np.zeros(0)
        self._scan_cache.clear()

    # ------------------------------------------------------------------ time

    def step(self, commands: dict[str, Command] | None = None) -> None:
        """Advance the world by dt. Robots missing from `commands` get STOP."""
        commands = commands or {}
        for rid in commands:
            if rid not in self._ids:
                raise ConfigError("commands", rid, "no such robot in the world")
        dt = self.dt
        rc = self.cfg.robot
        n = len(self._ids)
        if n:
            cmd = np.array([_command_tuple(rid, commands.get(rid, STOP)) for rid in self._ids])
            v, w = limit_speeds(self._vel[:, 0], self._vel[:, 1], cmd[:, 0], cmd[:, 1], dt,
                                rc.v_max_mps, rc.omega_max_rps, rc.a_max_mps2, rc.alpha_max_rps2)
            new = integrate(self._poses, v, w, dt)
            self._resolve_collisions(new)
            v = np.where(self._blocked, 0.0, v)
            self._poses = new
            self._vel = np.column_stack([v, w])
        self.wind.step(dt)
        self.tick += 1
        self.t = self.tick * dt
        self.plume.step(self.t, dt, self.wind.vector)
        self._orient_plume()
        if n:
            for rid in self._ids:
                self._noise[rid].draw()
            xy = self._poses[:, :2]
            self._true_c = self.plume.concentration(xy)
            uniforms = np.array([self._noise[r].patch_uniform for r in self._ids])
            normals = np.array([self._noise[r].gas_normal for r in self._ids])
            self.gas.update(self.plume.sample(xy, uniforms), dt, normals)
        self._scan_cache.clear()

    def _resolve_collisions(self, new: np.ndarray) -> None:
        """Revert blocked moves in `new` (in place) and count contacts that start this tick.

        A contact goes on while the two stay within one maximal step (v_max dt) of touching, so
        a robot pushing into a wall, stopped and pushing again, counts once, not every tick.
        """
        old = self._poses
        r = self.radius
        n = len(old)
        hit_obstacle = self.arena.clearance(new[:, :2], r) < 0
        blocked = hit_obstacle.copy()
        struck: set[tuple[int, int]] = set()
        while True:
            pos = np.where(blocked[:, None], old[:, :2], new[:, :2])
            d2 = ((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1)
            ii, jj = np.nonzero(np.triu(d2 < (2 * r) ** 2, k=1))
            struck.update(zip(ii.tolist(), jj.tolist()))
            newly = np.zeros(n, dtype=bool)
            newly[ii] = True
            newly[jj] = True
            newly &= ~blocked
            if not newly.any():
                break
            blocked |= newly
        new[blocked, :2] = old[blocked, :2]
        self._blocked = blocked
        slack = self.cfg.robot.v_max_mps * self.dt
        # obstacles
        self.stats["collisions_obstacle"] += int((hit_obstacle & ~self._touching_obstacle).sum())
        still_close = self.arena.clearance(new[:, :2], r) < slack
        self._touching_obstacle = hit_obstacle | (self._touching_obstacle & still_close)
        # robot pairs
        struck_ids = {(self._ids[i], self._ids[j]) for i, j in struck}
        self.stats["collisions_robot"] += len(struck_ids - self._touching_pairs)
        index = {rid: k for k, rid in enumerate(self._ids)}
        lingering = set()
        for a, b in self._touching_pairs:
            gap = float(np.hypot(*(new[index[a], :2] - new[index[b], :2]))) - 2 * r
            if gap < 2 * slack:
                lingering.add((a, b))
        self._touching_pairs = struck_ids | lingering

    # ------------------------------------------------------------------ sensing

    def wind_at(self, xy) -> np.ndarray:
        """(K, 2) true air velocity at points xy (K, 2), world frame."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        if self.cfg.wind.source == "plume":
            return self.plume.wind_at(xy)
        return self.wind.at(xy)

    def observe(self, robot_id: str) -> Observation:
        """What robot `robot_id` senses now (after the last step). Never changes the world."""
        i = self._index(robot_id)
        noise = self._noise[robot_id]
        true_pose = self._poses[i]
        wind = self.wind_at(true_pose[None, :2])[0]
        return Observation(
            t=self.t,
            pose=self.pose_sensor.read(true_pose, noise.pose_normals),
            velocity=self._vel[i].copy(),
            wind=self.anemometer.read(wind, noise.wind_normals),
            gas=float(self.gas.reading[i]),
            detection=bool(self.gas.detected[i]),
            ranges=self._scan(robot_id, i),
            range_angles=self.laser.angles.copy(),
            faults=(),
            tick=self.tick,
            swarm_size=len(self._ids),
            extra={"concentration": float(self._true_c[i]), "blocked": bool(self._blocked[i])},
        )

    def _scan(self, robot_id: str, i: int) -> np.ndarray:
        if not self.cfg.laser.enabled:
            return np.zeros(0)
        cached = self._scan_cache.get(robot_id)
        if cached is None:
            ranges = self.laser.scan(self.arena, self._poses, self.radius, i,
                                     self._noise[robot_id].laser_normals)
            self._scan_cache[robot_id] = cached = (self.tick, ranges)
        return cached[1].copy()

    # ------------------------------------------------------------------ helpers

    def _orient_plume(self) -> None:
        set_wind = getattr(self.plume, "set_wind", None)
        if set_wind is not None:
            set_wind(self.wind.vector)

    def _index(self, robot_id: str) -> int:
        try:
            return self._ids.index(robot_id)
        except ValueError:
            raise ConfigError("robot_id", robot_id, "no such robot in the world") from None

    def _check_pose(self, pose) -> np.ndarray:
        try:
            p = np.asarray(pose, dtype=float).reshape(3)
        except (TypeError, ValueError):
            raise ConfigError("pose", pose, "must be three numbers (x, y, theta)") from None
        if not np.all(np.isfinite(p)):
            raise ConfigError("pose", list(p), "must be finite")
        p[2] = float(wrap_angle(p[2]))
        return p

    def _check_free(self, robot_id: str, xy: np.ndarray, others: np.ndarray) -> None:
        if self.arena.clearance(xy[None], self.radius)[0] < 0:
            raise ConfigError("pose", xy.tolist(), f"robot {robot_id} would overlap a wall or obstacle")
        if len(others) and (((others - xy) ** 2).sum(1) < (2 * self.radius) ** 2).any():
            raise ConfigError("pose", xy.tolist(), f"robot {robot_id} would overlap another robot")

    def _check_region(self, region) -> tuple[float, float, float, float]:
        if region is None:
            return (0.0, self.arena.width, 0.0, self.arena.height)
        try:
            xmin, xmax, ymin, ymax = (float(v) for v in region)
        except (TypeError, ValueError):
            raise ConfigError("region", region, "must be (xmin, xmax, ymin, ymax)") from None
        if not all(math.isfinite(v) for v in (xmin, xmax, ymin, ymax)) or xmin >= xmax or ymin >= ymax:
            raise ConfigError("region", list(region), "needs finite xmin < xmax and ymin < ymax")
        if xmin < 0 or ymin < 0 or xmax > self.arena.width or ymax > self.arena.height:
            raise ConfigError("region", list(region), "must lie inside the arena")
        return xmin, xmax, ymin, ymax

    def _add_unchecked(self, robot_id: str, pose: np.ndarray) -> None:
        """Insert a robot at its sorted place in every per-robot array."""
        i = bisect.bisect_left(self._ids, robot_id)
        self._ids.insert(i, robot_id)
        self._poses = np.insert(self._poses, i, pose, axis=0)
        self._vel = np.insert(self._vel, i, 0.0, axis=0)
        self._blocked = np.insert(self._blocked, i, False)
        self._touching_obstacle = np.insert(self._touching_obstacle, i, False)
        self._true_c = np.insert(self._true_c, i, 0.0)
        self.gas.insert(i)
        self._noise[robot_id] = _RobotNoise(self.seed, robot_id, len(self.laser.angles),
                                            self.laser.noise_std > 0)
        self._scan_cache.clear()


def _command_tuple(robot_id: str, cmd) -> tuple[float, float]:
    """(v, omega) of a command; a malformed one is a ConfigError naming the robot."""
    try:
        v, w = float(cmd.v), float(cmd.omega)
    except (AttributeError, TypeError, ValueError):
        raise ConfigError(f"commands.{robot_id}", cmd, "must be a swarmd.driver.Command") from None
    if not (math.isfinite(v) and math.isfinite(w)):
        raise ConfigError(f"commands.{robot_id}", cmd, "v and omega must be finite")
    return v, w
