"""The simulated world as arrays: B independent trials of N robots, stepped in one call.

    world = BatchWorld(cfg, seeds=[1, 2, 3])
    obs, info = world.reset(options={"robots": ["r00", "r01"], "release_region": (10, 12, 19, 21)})
    obs, info = world.step(commands)          # commands (B, N, 2): v (m/s), omega (rad/s)

in the manner of Gymnasium's `reset(seed, options)` / `step(action)`, usable from a notebook
without Zenoh (docs/world.md). `World` is the one-trial face of it the lockstep sim server, the
device emulators and the tests use: robots by id, `observe(robot_id)` -> swarmd Observation,
`step({robot_id: Command})`.

Every trial has the same arena, robots (ids) and configuration, and its own seed: its own
release, wind meander, plume and sensor noise. A tick (`step`) applies the commands with speed
and acceleration limits, prevents collisions, advances wind and plume, and updates the sensors;
observations are read after the step and never change the state.

Randomness (Gymnasium style: the world owns it). A trial's seed is split into named streams:
release positions (a numpy Generator), plume (a Generator: the filament puffs). Sensor noise,
odour-patch draws and the wind meander are counter-based (sim/noise.py): a pure function of the
trial's seed, the robot's id, the tick and the stream. Adding a robot therefore never perturbs
the plume or another robot's readings, trials never perturb each other, and one seed with one
command sequence gives bit-identical observations.

Collisions. A robot's move is blocked (it keeps its old position, takes the new heading, and its
speed drops to 0) when its new disc would overlap an obstacle or another robot's new disc; moves
are reverted until no overlap is left, which always ends because the old state had none. A
contact is counted once when it starts: per robot for obstacles, per pair for robots.
"""

from __future__ import annotations

import bisect
import math
from typing import Sequence

import numpy as np

from sim import noise
from sim.arena import Arena
from sim.config import WorldConfig
from sim.kinematics import integrate, limit_speeds, wrap_angle
from sim.plumes import make_plume
from sim.sensors import GasSensors, Laser, anemometer, pose_reading
from sim.spatial import PairCache
from sim.wind import Wind
from swarmd.driver import STOP, Command, Observation
from swarmd.errors import ConfigError

#: candidate positions tried per robot before a release region is declared too crowded
RELEASE_ATTEMPTS = 20_000
_RELEASE_BLOCK = 256


class PlumeSet:
    """The plumes of B trials behind one interface: a stateless model (the Gaussian plume) is
    one object evaluated for all trials at once; a file of frames is shared (it holds no random
    state); a filament plume has one object per trial (its own puffs)."""

    def __init__(self, cfg, bounds, trials: int):
        self.cfg, self.bounds = cfg, bounds
        first = make_plume(cfg, bounds)
        self.shared = first if (getattr(first, "batched", False) or cfg.model == "file") else None
        self.each = None if self.shared is not None else [first] + [make_plume(cfg, bounds) for _ in range(trials - 1)]
        self.trials = trials

    @property
    def source_xy(self) -> np.ndarray:
        return (self.shared or self.each[0]).source_xy

    def trial(self, b: int):
        """The plume object of trial b (for pictures and the one-trial World)."""
        return self.shared if self.shared is not None else self.each[b]

    def reset(self, rngs: list) -> None:
        if self.shared is not None:
            self.shared.reset(rngs[0])
        else:
            for p, rng in zip(self.each, rngs):
                p.reset(rng)

    def select(self, trials: np.ndarray) -> None:
        if self.each is not None:
            self.each = [self.each[b] for b in trials]
        self.trials = len(trials)

    def step(self, t: float, dt: float, winds: np.ndarray) -> None:
        if self.shared is not None:
            self.shared.step(t, dt, winds[0])
        else:
            for p, w in zip(self.each, winds):
                p.step(t, dt, w)

    def orient(self, winds: np.ndarray) -> None:
        plumes = [self.shared] if self.shared is not None else self.each
        for p, w in zip(plumes, winds):
            set_wind = getattr(p, "set_wind", None)
            if set_wind is not None:
                set_wind(w)

    def concentration(self, xy: np.ndarray, winds: np.ndarray) -> np.ndarray:
        if self.shared is not None and getattr(self.shared, "batched", False):
            return self.shared.concentration_batch(xy, winds)
        return np.stack([self.trial(b).concentration(xy[b]) if xy.shape[1] else np.zeros(0)
                         for b in range(len(xy))])

    def sample(self, xy: np.ndarray, winds: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
        if self.shared is not None and getattr(self.shared, "batched", False):
            return self.shared.sample_batch(xy, winds, uniforms)
        return np.stack([self.trial(b).sample(xy[b], uniforms[b]) if xy.shape[1] else np.zeros(0)
                         for b in range(len(xy))])

    def wind_at(self, xy: np.ndarray) -> np.ndarray | None:
        """(B, N, 2) wind from the model's own data (frames files), or None."""
        if self.trial(0).wind_at(np.zeros((1, 2))) is None:
            return None
        return np.stack([self.trial(b).wind_at(xy[b]) for b in range(len(xy))])


class BatchWorld:
    """B trials x N robots of the simulated world; see the module docstring and docs/world.md."""

    def __init__(self, cfg: WorldConfig | dict, seeds: int | Sequence[int] = 0, *,
                 laser_reach_m: float | None = None):
        self.cfg = WorldConfig.model_validate(cfg)
        self.dt = float(self.cfg.dt)
        self.arena = Arena.from_config(self.cfg.arena)
        self.radius = float(self.cfg.robot.radius_m)
        self.laser = Laser.from_config(self.cfg.laser)
        if laser_reach_m is not None and not (math.isfinite(laser_reach_m) and laser_reach_m > 0):
            raise ConfigError("laser_reach_m", laser_reach_m, "must be a finite number > 0")
        #: rays stop here (None: the laser's range_max); see Laser.scan_all
        self.laser_reach_m = laser_reach_m
        self._bounds = (0.0, self.arena.width, 0.0, self.arena.height)
        self._free_cells = None
        self.reset(seeds)

    # ------------------------------------------------------------------ lifecycle

    def reset(self, seed: int | Sequence[int] | None = None, options: dict | None = None):
        """The same world at t = 0 with fresh random streams; returns (observations, info).

        `seed`: one seed per trial (a number for one trial; None keeps the current seeds).
        `options` (all optional): "robots" (ids) placed by `random_release` in "release_region"
        (one (xmin, xmax, ymin, ymax) for all trials or one per trial) at least
        "min_separation_m" apart; or "poses" {robot id: (3,) or (B, 3)} placed as given. Without
        options the world is empty."""
        if seed is None:
            seeds = list(self.seeds)
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [seed]
        else:
            seeds = list(seed)
        if not seeds:
            raise ConfigError("seeds", seeds, "need at least one trial")
        for s in seeds:
            if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
                raise ConfigError("seed", s, "must be an integer >= 0")
        self.seeds = [int(s) for s in seeds]
        b = len(self.seeds)
        self.keys = np.array([noise.trial_key(s) for s in self.seeds], dtype=np.uint64)
        streams = [np.random.SeedSequence(s).spawn(3) for s in self.seeds]
        self._release_rngs = [np.random.default_rng(ss[0]) for ss in streams]
        self.wind = Wind.from_config(self.cfg.wind)
        self.wind.reset(self.keys)
        self.plumes = PlumeSet(self.cfg.plume, self._bounds, b)
        if self.arena.inside_obstacle(self.plumes.source_xy[None])[0]:
            raise ConfigError("plume.source_xy", self.plumes.source_xy.tolist(),
                              "the source is outside the arena or inside an obstacle")
        if self.cfg.wind.source == "plume" and self.plumes.trial(0).wind_at(np.zeros((1, 2))) is None:
            raise ConfigError("wind.source", "plume", "the plume model carries no wind grids")
        self.plumes.reset([np.random.default_rng(ss[2]) for ss in streams])
        self.t = 0.0
        self.tick = 0
        self._ids: list[str] = []
        self._rkeys = np.zeros(0, dtype=np.uint64)
        self.pose = np.zeros((b, 0, 3))
        self.vel = np.zeros((b, 0, 2))
        self.blocked = np.zeros((b, 0), dtype=bool)
        self._touching_obstacle = np.zeros((b, 0), dtype=bool)
        self._touching_pairs = np.zeros(0, dtype=np.int64)  # keys (trial*N + i)*N + j, i < j
        self.true_c = np.zeros((b, 0))
        g = self.cfg.gas
        self.gas = GasSensors(g.tau_s, g.noise_std, self.cfg.gas_threshold(), self.cfg.gas_release_level(), b)
        self.collisions_robot = np.zeros(b, dtype=np.int64)
        self.collisions_obstacle = np.zeros(b, dtype=np.int64)
        self._scan_cache: tuple[int, np.ndarray] | None = None
        self._laser_pairs = PairCache(skin=0.25)  # robots a laser can see
        self._contact_pairs = PairCache(skin=0.1)  # robots that may touch
        self.plumes.orient(self.wind.vectors)
        options = dict(options or {})
        if options.get("poses"):
            for rid, pose in options["poses"].items():
                self.add_robot(rid, pose)
        if options.get("robots"):
            self.random_release(options["robots"], options.get("release_region"),
                                options.get("min_separation_m", 0.5))
        return self.observation(), self.info()

    @property
    def trials(self) -> int:
        return len(self.seeds)

    @property
    def robot_ids(self) -> list[str]:
        return list(self._ids)

    def select(self, trials) -> None:
        """Keep only the given trials (indices or a boolean mask), in that order: the batch
        engine drops trials that have finished."""
        idx = np.flatnonzero(trials) if np.asarray(trials).dtype == bool else np.asarray(trials, dtype=np.int64)
        n = len(self._ids)
        old_b = np.asarray(self._touching_pairs // (n * n)) if n else np.zeros(0, dtype=np.int64)
        remap = np.full(self.trials, -1, dtype=np.int64)
        remap[idx] = np.arange(len(idx))
        keep = remap[old_b] >= 0 if len(old_b) else np.zeros(0, dtype=bool)
        rest = self._touching_pairs[keep] % (n * n) if n else self._touching_pairs[keep]
        self._touching_pairs = np.sort(remap[old_b[keep]] * n * n + rest) if n else self._touching_pairs[keep]
        self.seeds = [self.seeds[b] for b in idx]
        self.keys = self.keys[idx]
        self._release_rngs = [self._release_rngs[b] for b in idx]
        self.wind.select(idx)
        self.plumes.select(idx)
        for name in ("pose", "vel", "blocked", "_touching_obstacle", "true_c"):
            setattr(self, name, getattr(self, name)[idx])
        self.gas.select(idx)
        self.collisions_robot = self.collisions_robot[idx]
        self.collisions_obstacle = self.collisions_obstacle[idx]
        if self._scan_cache is not None:
            self._scan_cache = (self._scan_cache[0], self._scan_cache[1][idx])

    # ------------------------------------------------------------------ robots

    def index(self, robot_id: str) -> int:
        try:
            return self._ids.index(robot_id)
        except ValueError:
            raise ConfigError("robot_id", robot_id, "no such robot in the world") from None

    def add_robot(self, robot_id: str, pose=(0.0, 0.0, 0.0)) -> None:
        """Place a new robot in every trial; pose (3,) for all or (B, 3) one per trial. Its disc
        must be free of obstacles and of other robots."""
        if not isinstance(robot_id, str) or not robot_id:
            raise ConfigError("robot_id", robot_id, "must be a non-empty string")
        if robot_id in self._ids:
            raise ConfigError("robot_id", robot_id, "already in the world")
        p = self._check_pose(pose)
        for b in range(self.trials):
            self._check_free(robot_id, p[b, :2], self.pose[b, :, :2])
        self._insert(robot_id, p)
        i = self.index(robot_id)
        self.true_c[:, i] = self.plumes.concentration(self.pose[:, i : i + 1, :2], self.wind.vectors)[:, 0]

    def remove_robot(self, robot_id: str) -> None:
        i = self.index(robot_id)
        n = len(self._ids)
        del self._ids[i]
        self._rkeys = np.delete(self._rkeys, i)
        for name in ("pose", "vel", "blocked", "_touching_obstacle", "true_c"):
            setattr(self, name, np.delete(getattr(self, name), i, axis=1))
        self.gas.remove(i)
        self._renumber_pairs(n, lambda k: np.where(k > i, k - 1, k), drop=i)
        self._scan_cache = None

    def random_release(self, robot_ids: list[str], region=None, min_separation_m: float = 0.5) -> None:
        """Place robots (adding any not yet in the world) at random, collision-free positions.

        Positions are uniform in region (xmin, xmax, ymin, ymax) (default the whole arena; one
        region for every trial, or a list of B), at least min_separation_m apart centre to centre
        (and never overlapping), clear of obstacles; headings are uniform. Each trial draws from
        its own release stream, robots in the given order. On an occupancy-grid map candidates
        are drawn only from cells where a robot fits, so a crowded or pathological map fails
        fast with one clear error instead of searching."""
        sep = float(min_separation_m)
        if not (math.isfinite(sep) and sep >= 0):
            raise ConfigError("min_separation_m", min_separation_m, "must be a finite number >= 0")
        sep = max(sep, 2.0 * self.radius)
        ids = list(robot_ids)
        if len(set(ids)) != len(ids):
            raise ConfigError("robot_ids", ids, "contains duplicates")
        regions = self._regions(region)
        self._insert_many([rid for rid in ids if rid not in self._ids])
        moving = set(ids)
        for b in range(self.trials):
            still = np.array([r not in moving for r in self._ids], dtype=bool)
            fixed = self.pose[b, still, :2].reshape(-1, 2)
            placed = self._release_trial(b, len(ids), regions[b], sep, fixed)
            index = {r: i for i, r in enumerate(self._ids)}
            for rid, p in zip(ids, placed):
                i = index[rid]
                self.pose[b, i] = p
                self.vel[b, i] = 0.0
        self._touching_obstacle[:] = False
        self._touching_pairs = np.zeros(0, dtype=np.int64)
        self.true_c = self.plumes.concentration(self.pose[..., :2], self.wind.vectors) if self._ids else self.true_c
        self._scan_cache = None

    def _release_trial(self, b: int, n: int, region, sep: float, fixed: np.ndarray) -> list[np.ndarray]:
        """n poses in `region` for trial b, in order, from its release stream: candidates come in
        blocks; the first of a block at least `sep` from every robot placed so far (a grid of
        cells of side `sep` finds those near it) and clear of obstacles is taken."""
        xmin, xmax, ymin, ymax = region
        rng = self._release_rngs[b]
        cells = self._release_cells(region)
        grid: dict[tuple[int, int], list[np.ndarray]] = {}

        def cell(p) -> tuple[int, int]:
            return int(math.floor(p[0] / sep)) if sep > 0 else 0, int(math.floor(p[1] / sep)) if sep > 0 else 0

        def far_enough(p) -> bool:
            cx, cy = cell(p)
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    for q in grid.get((cx + dx, cy + dy), ()):
                        if (p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 < sep * sep:
                            return False
            return True

        for q in fixed:
            grid.setdefault(cell(q), []).append(q)
        placed: list[np.ndarray] = []
        for _ in range(n):
            tried = 0
            while True:
                if tried >= RELEASE_ATTEMPTS:
                    raise ConfigError("region", list(region),
                                      f"cannot place {n} robots {sep:g} m apart clear of obstacles")
                k = _RELEASE_BLOCK
                if cells is None:
                    xy = np.column_stack([rng.uniform(xmin, xmax, k), rng.uniform(ymin, ymax, k)])
                else:
                    cx, cy, res = cells
                    pick = rng.integers(0, len(cx), k)
                    xy = np.column_stack([cx[pick] + res * rng.random(k), cy[pick] + res * rng.random(k)])
                    xy = np.clip(xy, [xmin, ymin], [xmax, ymax])
                heading = rng.uniform(-math.pi, math.pi, k)
                tried += k
                clear = self.arena.clearance(xy, self.radius) >= 0
                c = next((c for c in np.flatnonzero(clear) if far_enough(xy[c])), None)
                if c is not None:
                    p = np.array([xy[c, 0], xy[c, 1], heading[c]])
                    placed.append(p)
                    grid.setdefault(cell(p), []).append(p[:2])
                    break
        return placed

    def _release_cells(self, region):
        """Lower-left corners of the map cells in `region` where a robot's disc fits anywhere in
        the cell (None without a map). Raises at once when there is none."""
        grid = self.arena.grid
        if grid is None:
            return None
        if self._free_cells is None:
            from scipy.ndimage import distance_transform_edt

            # distance (m) from each free cell's centre to the nearest occupied cell's centre
            d = distance_transform_edt(~grid.occupied) * grid.resolution
            fits = (~grid.occupied) & (d - grid.resolution * (0.5 + math.sqrt(0.5)) >= self.radius)
            rows, cols = np.nonzero(fits)
            self._free_cells = (grid.origin[0] + cols * grid.resolution, grid.origin[1] + rows * grid.resolution)
        cx, cy = self._free_cells
        xmin, xmax, ymin, ymax = region
        res = grid.resolution
        inside = (cx >= xmin) & (cx + res <= xmax) & (cy >= ymin) & (cy + res <= ymax)
        if not inside.any():
            raise ConfigError("region", list(region), f"no free map cell in it fits a robot of radius {self.radius:g} m")
        return cx[inside], cy[inside], res

    # ------------------------------------------------------------------ time

    def step(self, commands=None, observe: bool = True):
        """Advance every trial by dt. `commands` (B, N, 2) [v, omega], or None (all stop).
        Returns (observations, info) (None with observe=False: the caller reads them later)."""
        b, n = self.trials, len(self._ids)
        dt = self.dt
        rc = self.cfg.robot
        if n:
            cmd = np.zeros((b, n, 2)) if commands is None else np.asarray(commands, dtype=float)
            if cmd.shape != (b, n, 2):
                raise ConfigError("commands", cmd.shape, f"must be ({b}, {n}, 2): [v, omega] per trial and robot")
            if not np.all(np.isfinite(cmd)):
                raise ConfigError("commands", "non-finite", "v and omega must be finite")
            v, w = limit_speeds(self.vel[..., 0], self.vel[..., 1], cmd[..., 0], cmd[..., 1], dt,
                                rc.v_max_mps, rc.omega_max_rps, rc.a_max_mps2, rc.alpha_max_rps2)
            new = integrate(self.pose, v, w, dt)
            self._resolve_collisions(new)
            v = np.where(self.blocked, 0.0, v)
            self.pose = new
            self.vel = np.stack([v, w], axis=-1)
        self.tick += 1
        self.t = self.tick * dt
        self.wind.step(dt, self.tick)
        winds = self.wind.vectors
        self.plumes.step(self.t, dt, winds)
        self.plumes.orient(winds)
        if n:
            xy = self.pose[..., :2]
            self.true_c = self.plumes.concentration(xy, winds)
            patch = noise.uniforms(self.keys, self._rkeys, self.tick, noise.PATCH)[..., 0]
            gas_noise = (noise.normals(self.keys, self._rkeys, self.tick, noise.GAS)[..., 0]
                         if self.cfg.gas.noise_std > 0 else None)
            self.gas.update(self.plumes.sample(xy, winds, patch), dt, gas_noise)
        self._scan_cache = None
        return (self.observation(), self.info()) if observe else None

    def _resolve_collisions(self, new: np.ndarray) -> None:
        """Revert blocked moves in `new` (in place) and count contacts that start this tick.

        A contact goes on while the two stay within one maximal step (v_max dt) of touching, so
        a robot pushing into a wall, stopped and pushing again, counts once, not every tick."""
        b, n = new.shape[:2]
        old = self.pose
        r = self.radius
        flat_new = new[..., :2].reshape(-1, 2)
        flat_old = old[..., :2].reshape(-1, 2)
        clear_new = self.arena.clearance(flat_new, r)
        hit_obstacle = (clear_new < 0).reshape(b, n)
        blocked = hit_obstacle.reshape(-1).copy()
        groups = np.repeat(np.arange(b), n)
        move = float(np.sqrt(((flat_new - flat_old) ** 2).sum(-1)).max()) if len(flat_new) else 0.0
        ci, cj = self._contact_pairs.pairs(flat_old, groups, 2 * r + 2 * move + 1e-9)
        struck = np.zeros(len(ci), dtype=bool)
        while len(ci):
            pos = np.where(blocked[:, None], flat_old, flat_new)
            d = pos[ci] - pos[cj]
            touch = (d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) < (2 * r) ** 2
            struck |= touch
            newly = np.zeros(b * n, dtype=bool)
            newly[ci[touch]] = True
            newly[cj[touch]] = True
            newly &= ~blocked
            if not newly.any():
                break
            blocked |= newly
        blocked = blocked.reshape(b, n)
        new[blocked, :2] = old[blocked, :2]
        self.blocked = blocked
        slack = self.cfg.robot.v_max_mps * self.dt
        # obstacles
        self.collisions_obstacle += (hit_obstacle & ~self._touching_obstacle).sum(axis=1)
        flat_blocked = blocked.reshape(-1)
        if flat_blocked.any():  # reverted robots stand where they stood: their clearance again
            clear_new = clear_new.copy()
            clear_new[flat_blocked] = self.arena.clearance(flat_old[flat_blocked], r)
        still_close = (clear_new < slack).reshape(b, n)
        self._touching_obstacle = hit_obstacle | (self._touching_obstacle & still_close)
        # robot pairs, keyed (trial*N + i)*N + j with i < j robot indices
        si, sj = ci[struck], cj[struck]
        struck_keys = np.unique((si // n * n + si % n) * n + sj % n) if len(si) else np.zeros(0, dtype=np.int64)
        fresh = ~np.isin(struck_keys, self._touching_pairs)
        if fresh.any():
            self.collisions_robot += np.bincount(struck_keys[fresh] // (n * n), minlength=b)
        tp = self._touching_pairs
        if len(tp):
            tb, rest = tp // (n * n), tp % (n * n)
            ti, tj = rest // n, rest % n
            gap = np.hypot(*(new[tb, ti, :2] - new[tb, tj, :2]).T) - 2 * r
            tp = tp[gap < 2 * slack]
        self._touching_pairs = np.union1d(struck_keys, tp)

    # ------------------------------------------------------------------ sensing

    def winds_at(self, xy: np.ndarray) -> np.ndarray:
        """(B, K, 2) true air velocity at points xy (B, K, 2), world frame."""
        xy = np.asarray(xy, dtype=float)
        if self.cfg.wind.source == "plume":
            return self.plumes.wind_at(xy)
        return np.broadcast_to(self.wind.vectors[:, None, :], xy.shape).copy()

    def ranges(self) -> np.ndarray:
        """(B, N, M) laser ranges now (float32 precision, inf = no return); cached per tick."""
        if self._scan_cache is not None and self._scan_cache[0] == self.tick:
            return self._scan_cache[1]
        b, n = self.trials, len(self._ids)
        if not self.cfg.laser.enabled:
            out = np.zeros((b, n, 0))
        elif n == 0:
            out = np.zeros((b, 0, len(self.laser.angles)))
        else:
            normals = (noise.normals(self.keys, self._rkeys, self.tick, noise.LASER, len(self.laser.angles))
                       if self.laser.noise_std > 0 else None)
            reach = self.laser_reach_m if self.laser.noise_std == 0 else None
            out = self.laser.scan_all(self.arena, self.pose, self.radius, reach, normals, self._laser_pairs)
        self._scan_cache = (self.tick, out)
        return out

    @property
    def beam_angles(self) -> np.ndarray:
        """(M,) robot-frame beam angles (rad); empty with the laser off."""
        return self.laser.angles.copy() if self.cfg.laser.enabled else np.zeros(0)

    def observation(self) -> dict:
        """What every robot senses now (after the last step), as arrays:
        t, tick, pose (B, N, 3), velocity (B, N, 2), wind (B, N, 2), gas (B, N), detection (B, N),
        ranges (B, N, M), angles (M,). Reading it never changes the world."""
        n = len(self._ids)
        pose_noise = (noise.normals(self.keys, self._rkeys, self.tick, noise.POSE, 3)
                      if n and (self.cfg.pose.noise_std_m > 0 or self.cfg.pose.noise_std_rad > 0) else None)
        wind_noise = (noise.normals(self.keys, self._rkeys, self.tick, noise.WIND, 2)
                      if n and self.cfg.anemometer.noise_std_mps > 0 else None)
        return {
            "t": self.t,
            "tick": self.tick,
            "pose": pose_reading(self.pose, self.cfg.pose.noise_std_m, self.cfg.pose.noise_std_rad, pose_noise),
            "velocity": self.vel.copy(),
            "wind": anemometer(self.winds_at(self.pose[..., :2]), self.cfg.anemometer.noise_std_mps, wind_noise),
            "gas": self.gas.reading.copy(),
            "detection": self.gas.detected.copy(),
            "ranges": self.ranges(),
            "angles": self.beam_angles,
        }

    def info(self) -> dict:
        """Ground truth beside the observations: true poses, concentrations, blocked moves and
        contact counts per trial."""
        return {
            "true_pose": self.pose.copy(),
            "concentration": self.true_c.copy(),
            "blocked": self.blocked.copy(),
            "collisions_robot": self.collisions_robot.copy(),
            "collisions_obstacle": self.collisions_obstacle.copy(),
            "wind": self.wind.vectors,
        }

    # ------------------------------------------------------------------ helpers

    def _regions(self, region) -> list[tuple[float, float, float, float]]:
        if region is None or (len(region) == 4 and not hasattr(region[0], "__len__")):
            return [self._check_region(region)] * self.trials
        regions = [self._check_region(r) for r in region]
        if len(regions) != self.trials:
            raise ConfigError("region", len(regions), f"give one region for all trials or one per trial ({self.trials})")
        return regions

    def _check_pose(self, pose) -> np.ndarray:
        try:
            p = np.asarray(pose, dtype=float)
            p = np.broadcast_to(p.reshape(-1, 3) if p.size != 3 else p.reshape(1, 3), (self.trials, 3)).copy()
        except (TypeError, ValueError):
            raise ConfigError("pose", pose, "must be three numbers (x, y, theta), or one such row per trial") from None
        if not np.all(np.isfinite(p)):
            raise ConfigError("pose", p.tolist(), "must be finite")
        p[:, 2] = wrap_angle(p[:, 2])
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

    def _insert(self, robot_id: str, pose: np.ndarray) -> None:
        """Insert a robot at its sorted place in every per-robot array (every trial)."""
        n = len(self._ids)
        i = bisect.bisect_left(self._ids, robot_id)
        self._ids.insert(i, robot_id)
        self._rkeys = np.insert(self._rkeys, i, noise.robot_key(robot_id))
        self.pose = np.insert(self.pose, i, pose, axis=1)
        self.vel = np.insert(self.vel, i, 0.0, axis=1)
        self.blocked = np.insert(self.blocked, i, False, axis=1)
        self._touching_obstacle = np.insert(self._touching_obstacle, i, False, axis=1)
        self.true_c = np.insert(self.true_c, i, 0.0, axis=1)
        self.gas.insert(i)
        self._renumber_pairs(n, lambda k: np.where(k >= i, k + 1, k), grow=True)
        self._scan_cache = None

    def _insert_many(self, robot_ids: list[str]) -> None:
        """Add robots (at the origin, to be placed) in one pass; contacts are forgotten."""
        if not robot_ids:
            return
        ids = sorted(set(self._ids) | set(robot_ids))
        old = {rid: i for i, rid in enumerate(self._ids)}
        src = np.array([old.get(rid, -1) for rid in ids])
        keep = src >= 0
        b, n = self.trials, len(ids)

        def grow(a, fill, tail=()):
            out = np.full((b, n, *tail), fill, dtype=a.dtype)
            out[:, keep] = a[:, src[keep]]
            return out

        self.pose = grow(self.pose, 0.0, (3,))
        self.vel = grow(self.vel, 0.0, (2,))
        self.blocked = grow(self.blocked, False)
        self._touching_obstacle = grow(self._touching_obstacle, False)
        self.true_c = grow(self.true_c, 0.0)
        g = self.gas
        g.level, g.reading, g.detected = grow(g.level, 0.0), grow(g.reading, 0.0), grow(g.detected, False)
        self._ids = ids
        self._rkeys = np.array([noise.robot_key(r) for r in ids], dtype=np.uint64)
        self._touching_pairs = np.zeros(0, dtype=np.int64)
        self._scan_cache = None

    def _renumber_pairs(self, n_old: int, shift, drop: int | None = None, grow: bool = False) -> None:
        tp = self._touching_pairs
        if not len(tp) or n_old == 0:
            self._touching_pairs = np.zeros(0, dtype=np.int64)
            return
        tb, rest = tp // (n_old * n_old), tp % (n_old * n_old)
        ti, tj = rest // n_old, rest % n_old
        if drop is not None:
            keep = (ti != drop) & (tj != drop)
            tb, ti, tj = tb[keep], ti[keep], tj[keep]
        n_new = n_old + 1 if grow else n_old - 1
        ti, tj = shift(ti), shift(tj)
        self._touching_pairs = np.sort((tb * n_new + ti) * n_new + tj) if n_new > 0 else np.zeros(0, dtype=np.int64)


class World:
    """One trial of the world, by robot id: what the lockstep sim server, the device emulators
    and the tests drive. A thin face of `BatchWorld` with B = 1 (the same arrays and code)."""

    def __init__(self, cfg: WorldConfig | dict, seed: int = 0, *, laser_reach_m: float | None = None):
        self._attach(BatchWorld(cfg, seed, laser_reach_m=laser_reach_m))

    @classmethod
    def of(cls, batch: BatchWorld) -> "World":
        """The one-trial face of an existing BatchWorld (its first trial)."""
        w = cls.__new__(cls)
        w._attach(batch)
        return w

    def _attach(self, batch: BatchWorld) -> None:
        self.batch = batch
        self.cfg = self.batch.cfg
        self.dt = self.batch.dt
        self.arena = self.batch.arena
        self.radius = self.batch.radius
        self.laser = self.batch.laser

    # ---- lifecycle
    def reset(self, seed: int | None = None, options: dict | None = None):
        """The same world at t = 0 with fresh random streams (all robots removed unless
        `options` places some); returns (observations, info) like BatchWorld.reset."""
        return self.batch.reset(seed, options)

    @property
    def seed(self) -> int:
        return self.batch.seeds[0]

    @property
    def t(self) -> float:
        return self.batch.t

    @property
    def tick(self) -> int:
        return self.batch.tick

    @property
    def robot_ids(self) -> list[str]:
        return self.batch.robot_ids

    @property
    def plume(self):
        return self.batch.plumes.trial(0)

    @property
    def wind(self) -> Wind:
        return self.batch.wind

    @property
    def gas(self) -> "_OneTrialGas":
        return _OneTrialGas(self.batch.gas)

    @property
    def stats(self) -> dict:
        return {"collisions_robot": int(self.batch.collisions_robot[0]),
                "collisions_obstacle": int(self.batch.collisions_obstacle[0])}

    def poses(self) -> dict[str, np.ndarray]:
        """True pose [x, y, theta] of every robot."""
        return {rid: self.batch.pose[0, i].copy() for i, rid in enumerate(self.batch._ids)}

    def detections(self) -> dict[str, bool]:
        """Each robot's current gas detection flag (what observe() would report)."""
        return {rid: bool(self.batch.gas.detected[0, i]) for i, rid in enumerate(self.batch._ids)}

    def add_robot(self, robot_id: str, pose=(0.0, 0.0, 0.0)) -> None:
        self.batch.add_robot(robot_id, pose)

    def remove_robot(self, robot_id: str) -> None:
        self.batch.remove_robot(robot_id)

    def random_release(self, robot_ids: list[str], region=None, min_separation_m: float = 0.5) -> None:
        self.batch.random_release(robot_ids, region, min_separation_m)

    # ---- time
    def step(self, commands: dict[str, Command] | None = None) -> None:
        """Advance the world by dt. Robots missing from `commands` get STOP."""
        commands = commands or {}
        ids = self.batch._ids
        for rid in commands:
            if rid not in ids:
                raise ConfigError("commands", rid, "no such robot in the world")
        cmd = np.array([[_command_tuple(rid, commands.get(rid, STOP)) for rid in ids]]).reshape(1, len(ids), 2)
        self.batch.step(cmd, observe=False)

    # ---- sensing
    def wind_at(self, xy) -> np.ndarray:
        """(K, 2) true air velocity at points xy (K, 2), world frame."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        return self.batch.winds_at(xy[None])[0]

    def observe(self, robot_id: str) -> Observation:
        """What robot `robot_id` senses now (after the last step). Never changes the world."""
        i = self.batch.index(robot_id)
        obs = self.batch.observation()
        return observation_of(obs, 0, i, self.batch)

    def observe_all(self) -> dict[str, Observation]:
        """Every robot's observation (one pass over the arrays)."""
        obs = self.batch.observation()
        return {rid: observation_of(obs, 0, i, self.batch) for i, rid in enumerate(self.batch._ids)}


class _OneTrialGas:
    """The first trial's gas sensor arrays (N,), for pictures and emulators."""

    def __init__(self, gas: GasSensors):
        self.reading = gas.reading[0]
        self.detected = gas.detected[0]
        self.level = gas.level[0]


def observation_of(obs: dict, b: int, i: int, world: BatchWorld) -> Observation:
    """Robot i of trial b as a swarmd Observation (what the lockstep server sends it)."""
    return Observation(
        t=float(obs["t"]),
        pose=obs["pose"][b, i].copy(),
        velocity=obs["velocity"][b, i].copy(),
        wind=obs["wind"][b, i].copy(),
        gas=float(obs["gas"][b, i]),
        detection=bool(obs["detection"][b, i]),
        ranges=obs["ranges"][b, i].copy(),
        range_angles=obs["angles"].copy(),
        faults=(),
        tick=int(obs["tick"]),
        swarm_size=len(world._ids),
        extra={"concentration": float(world.true_c[b, i]), "blocked": bool(world.blocked[b, i])},
    )


def _command_tuple(robot_id: str, cmd) -> tuple[float, float]:
    """(v, omega) of a command; a malformed one is a ConfigError naming the robot."""
    try:
        v, w = float(cmd.v), float(cmd.omega)
    except (AttributeError, TypeError, ValueError):
        raise ConfigError(f"commands.{robot_id}", cmd, "must be a swarmd.driver.Command") from None
    if not (math.isfinite(v) and math.isfinite(w)):
        raise ConfigError(f"commands.{robot_id}", cmd, "v and omega must be finite")
    return v, w
