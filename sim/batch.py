"""The batch engine: the world and every robot's brain stepped as arrays in one process.

    engine = BatchEngine(n_robots=10, world={"wind": {"speed_mps": 5}})
    outcomes = engine.run_trials([TrialSetup(seed=s, time_limit_s=60) for s in seeds])

The trials of one configuration step together: one BatchWorld of B trials x N robots, one call of
the brain (swarmd.control.brain_step) for all B x N robots per tick, finished trials dropped from
the batch as they end. It stands in for the processes engine (sim/processes.py: one swarmd agent
per robot over Zenoh) where speed matters: campaigns and scale studies. What it replaces is only
the bus: each robot's brain gets, each tick, the positions of the robots of its own trial within
its Delta_d (the robots whose same-tick states an agent would have received), in robot-id order,
and the observation exactly as the lockstep wire delivers it (drivers/sim_protocol.py
received_angles / received_ranges). Everything else (the world, the brain, the trial recorder,
the "established" rule, the outcome) is the same code the processes engine runs, so both give the
same trajectories for the same seed (tests/sim/test_engine_parity.py).

Speed-ups that change nothing the brain uses:
* the laser casts rays only as far as the obstacle force can feel them (robot radius + the
  obstacle influence range), when the laser is noise-free: beyond that every beam reads "no
  return", which the brain ignores anyway (docs/world.md);
* each robot's candidate peers come from a spatial index (sim/spatial.py) and are then decided
  by the brain's own Delta_d test.
"""

from __future__ import annotations

import time
from dataclasses import asdict
from typing import Callable

import numpy as np

from drivers.sim_protocol import received_angles
from sim.config import WorldConfig
from sim.spatial import PairCache
from sim.trial import (TrialRecorder, TrialSetup, cell_size, control_params, scoped_deliveries, nominal_d1, place_robots, release_region,
                       wind_direction)
from sim.world import BatchWorld, World
from swarmd.config import AgentSettings, deep_merge
from swarmd.control.brain import BrainState, Neighbours, brain_step, control_dt
from swarmd.control.params import ControlParams
from swarmd.errors import ConfigError
from swarmd.law import resolve_law

#: the most robots one batch world is asked to hold (B x N)
MAX_ROBOTS = 200_000


def _batch_key(setup: TrialSetup) -> str:
    """Setups that may step together: everything equal but the seed, the release region and the
    virtual sources the recorder scores the formation against (placed around the release)."""
    d = asdict(setup)
    for k in ("seed", "release_region", "virtual_sources"):
        d.pop(k)
    return repr(sorted(d.items()))


class BatchEngine:
    """Runs trials as arrays. One engine serves one robot count, world config, law and control
    table (like one SimSwarm); `run_trials` takes any number of setups and steps those that
    share a configuration together."""

    engine = "batch"

    def __init__(self, n_robots: int, world: WorldConfig | dict | None = None, *, law: str = "eq9",
                 control: dict | None = None, swarm_id: str = "batch", laser_reach: bool = True,
                 max_batch: int = 64):
        if not isinstance(n_robots, int) or isinstance(n_robots, bool) or not 1 <= n_robots <= MAX_ROBOTS:
            raise ConfigError("--robots", n_robots, f"must be an integer from 1 to {MAX_ROBOTS}")
        base = world.model_dump() if isinstance(world, WorldConfig) else dict(world or {})
        WorldConfig.model_validate(base)
        self.base_world = base
        self.n_robots = n_robots
        self.law_name = law
        self.law = resolve_law(law)
        self.control = dict(control or {})
        self.swarm_id = swarm_id
        self.robot_ids = [f"r{i:02d}" for i in range(n_robots)]
        self.laser_reach = laser_reach
        self.max_batch = max(1, int(max_batch))
        self.period = 1.0 / AgentSettings().rate_hz  # the agent's nominal control period
        #: the cell grid the processes engine's agents would use (for the delivery counts)
        self.cell_m = cell_size(self.control, WorldConfig.model_validate(base), self.law)
        self._peer_pairs = PairCache(skin=0.3)
        #: seconds spent per phase of a tick, summed over every tick run (bench/batch_speed.py)
        self.timings: dict[str, float] = {"observe": 0.0, "neighbours": 0.0, "brain": 0.0, "record": 0.0,
                                          "step": 0.0, "ticks": 0}
        self._trials = 0

    def __enter__(self) -> "BatchEngine":
        return self

    def __exit__(self, *exc) -> None:
        pass

    def close(self) -> None:
        pass

    def world_config(self, overrides: dict | None = None) -> WorldConfig:
        return WorldConfig.model_validate(deep_merge(self.base_world, overrides or {}))

    def run_trial(self, setup: TrialSetup, progress: Callable | None = None) -> dict:
        """One trial (the processes engine's interface)."""
        return self.run_trials([setup], progress)[0]

    def run_trials(self, setups: list[TrialSetup], progress: Callable | None = None) -> list[dict]:
        """Run every setup; outcomes in the order given. Setups that share a configuration step
        together, up to max_batch at a time. `progress(world)` is called after every tick of a
        one-trial batch (the `swarm sim` pictures) and `progress(None)` after every tick otherwise."""
        out: list[dict | None] = [None] * len(setups)
        groups: dict[str, list[int]] = {}
        for k, s in enumerate(setups):
            s.check()
            groups.setdefault(_batch_key(s), []).append(k)
        for members in groups.values():
            for start in range(0, len(members), self.max_batch):
                chunk = members[start : start + self.max_batch]
                for k, outcome in zip(chunk, self._run_batch([setups[k] for k in chunk], progress)):
                    out[k] = outcome
        return out  # type: ignore[return-value]

    # ------------------------------------------------------------------ one batch

    def _reach(self, params: ControlParams, cfg: WorldConfig) -> float | None:
        """How far the rays need to go: the brain's obstacle force ignores every beam whose
        clearance exceeds the influence range, and the wire's float32 rounding moves a range by
        at most 1e-6 of it."""
        if not self.laser_reach or params.obstacle_influence_m is None:
            return None
        need = (params.robot_radius_m + params.obstacle_influence_m) * (1 + 1e-5) + 1e-6
        return min(need, cfg.laser.range_max_m)

    def _run_batch(self, setups: list[TrialSetup], progress) -> list[dict]:
        wall0 = time.monotonic()
        setup0 = setups[0]
        cfg = self.world_config(setup0.world)
        params = control_params(self.control, setup0, cfg, self.law)
        world = BatchWorld(cfg, [s.seed for s in setups], laser_reach_m=self._reach(params, cfg))
        ids = self.robot_ids
        n = len(ids)
        regions = [None if s.initial_poses is not None else (s.release_region or release_region(cfg, n)) for s in setups]
        place_robots(world, setup0, ids, regions)
        d1 = nominal_d1(setup0, cfg, self.law)
        recorders = [TrialRecorder(s, ids, d1, wind_direction(cfg), world.dt) for s in setups]
        trial_ids = []
        for _ in setups:
            self._trials += 1
            trial_ids.append(f"{self.swarm_id}-{self._trials}")
        events: list[list[dict]] = [[] for _ in setups]
        live = list(range(len(setups)))  # which setups the world's trials are, in order
        state = BrainState.initial(len(setups) * n)
        last_t = np.full(len(setups) * n, np.nan)
        detecting = np.zeros((len(setups), n), dtype=bool)
        outcomes: dict[int, dict] = {}
        delivery = np.zeros((len(setups), 3))  # per trial: states, neighbours, robot-ticks (sampled)
        angles = received_angles(world.beam_angles)
        view = World.of(world) if len(setups) == 1 else None
        clock = time.perf_counter
        tm = self.timings
        t0 = clock()
        obs = world.observation()
        tm["observe"] += clock() - t0
        while live:
            b = len(live)
            t0 = clock()
            pose = obs["pose"].reshape(-1, 3)
            wind = obs["wind"].reshape(-1, 2)
            t = np.full(b * n, float(obs["t"]))
            neighbours = self._neighbours(params, pose, wind, b, n)
            t1 = clock()
            dt = control_dt(t, last_t, self.period)
            ranges = obs["ranges"].reshape(b * n, -1)
            v, omega, state, diag = brain_step(params, self.law, state, pose, wind, neighbours, ranges, angles, dt)
            if int(obs["tick"]) % 10 == 0:  # what scoped Zenoh would deliver, every 10th tick
                from swarmd.scope import MARGIN_M

                groups = np.repeat(np.arange(b), n)
                heard = scoped_deliveries(pose[:, :2], groups, diag["delta_d_m"] + MARGIN_M, self.cell_m)
                for k, s_ in enumerate(live):
                    delivery[s_] += (heard[k * n:(k + 1) * n].sum(), diag["n_neighbours"][k * n:(k + 1) * n].sum(), n)
            last_t = t
            cmds = np.stack([v, omega], axis=-1).reshape(b, n, 2)
            tick = int(obs["tick"])
            t2 = clock()
            self._detection_events(obs, live, detecting, ids, events)
            for k, s in enumerate(live):
                recorders[s].record(tick, float(obs["t"]), obs["pose"][k], obs["gas"][k], obs["detection"][k], cmds[k])
            t3 = clock()
            world.step(cmds, observe=False)
            t4 = clock()
            obs = world.observation()
            t5 = clock()
            tm["neighbours"] += t1 - t0
            tm["brain"] += t2 - t1
            tm["record"] += t3 - t2
            tm["step"] += t4 - t3
            tm["observe"] += t5 - t4
            tm["ticks"] += 1
            if progress is not None:
                progress(view)
            done = [k for k, s in enumerate(live) if recorders[s].finished(world.t)]
            if done:
                for k in done:
                    s = live[k]
                    outcomes[s] = recorders[s].outcome(
                        engine=self.engine, cfg=cfg, final_poses=world.pose[k], region=regions[s],
                        trial_id=trial_ids[s], sim_seconds=world.t, ticks=world.tick, wall0=wall0,
                        collisions={"collisions_robot": int(world.collisions_robot[k]),
                                    "collisions_obstacle": int(world.collisions_obstacle[k])},
                        events=events[s], world=view)
                    if delivery[s, 2]:
                        outcomes[s]["delivery"] = {"states_per_agent_tick": float(delivery[s, 0] / delivery[s, 2]),
                                                   "neighbours_per_agent_tick": float(delivery[s, 1] / delivery[s, 2]),
                                                   "reports": int(delivery[s, 2]), "estimated": True}
                keep = np.array([k not in done for k in range(b)])
                if keep.any():
                    world.select(keep)
                    robots = np.repeat(keep, n)
                    state = state.select(robots)
                    last_t = last_t[robots]
                    detecting = detecting[keep]
                    obs = world.observation()
                live = [s for k, s in enumerate(live) if keep[k]]
        return [outcomes[s] for s in range(len(setups))]

    def _neighbours(self, params: ControlParams, pose: np.ndarray, wind: np.ndarray, b: int, n: int) -> Neighbours:
        """Each robot's candidate peers: the robots of its own trial within the largest Delta_d
        any robot has now (the brain then applies each robot's own Delta_d), in index order."""
        if n < 2:
            return Neighbours.none()
        finite = np.all(np.isfinite(wind), axis=1)
        w = np.where(finite[:, None], wind, 0.0)
        speed = np.hypot(w[:, 0], w[:, 1])
        reach = float(np.max(params.distances(speed, self.law)[2]))
        owner, other = self._peer_pairs.edges(pose[:, :2], np.repeat(np.arange(b), n), reach * (1 + 1e-9) + 1e-12)
        return Neighbours(owner, pose[other, :2])

    def _detection_events(self, obs, live, detecting, ids, events) -> None:
        """The agents' detection / detection_lost events, from the same transitions."""
        det = obs["detection"]
        rises = det & ~detecting
        falls = ~det & detecting
        if rises.any() or falls.any():
            for k, s in enumerate(live):
                for i in np.flatnonzero(rises[k] | falls[k]):
                    kind = "detection" if det[k, i] else "detection_lost"
                    detail = f"gas={float(obs['gas'][k, i]):.4g}" if det[k, i] else ""
                    events[s].append({"robot": ids[i], "t": float(obs["t"]), "kind": kind, "detail": detail})
        detecting[:] = det
