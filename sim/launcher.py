"""Run a simulated swarm of real `swarmd` agent processes around one lockstep sim server.

    with SimSwarm(n_robots=10, world={"wind": {"speed_mps": 5}}, seed=1) as swarm:
        outcome = swarm.run_trial(TrialSetup(seed=1, seconds=120))

This process is the sim server and the Zenoh router (mode "router" on an explicit loopback
endpoint); each agent is `python -m swarmd.cli.agent_main` with a generated TOML config, a client of
that router. Agents are reused across trials: a trial starts with a "reset" control message
carrying the trial's control parameters, acknowledged by every agent with a "reset" event.

A trial ends after `seconds` of sim time when given (the `swarm sim` launcher); otherwise it is a
detection trial (the supervisor): it waits until the formation is established (see
`established()`), then gives the swarm `time_limit_s` to detect the plume.
"""

from __future__ import annotations

import copy
import logging
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim.config import WorldConfig
from sim.emulators import toml_text
from sim.server import SimServer
from sim.world import World
from swarmd.bus import open_session
from swarmd.control import formation_error
from swarmd.errors import ConfigError, SwarmdError
from swarmd.keys import check_id
from swarmd.law import resolve_law
from swarmd.zenoh_config import ZenohSettings, free_tcp_port

log = logging.getLogger("sim.launcher")

#: A formation counts as established once its metric holds for this long (s).
ESTABLISH_HOLD_S = 2.0
#: line: along-wind spread <= LINE_SPREAD * D1 and every neighbour gap within LINE_GAP of D1
LINE_SPREAD = 0.5
LINE_GAP = 0.3
#: hyperball: every robot's nearest neighbour within HYPERBALL_NN of D1
HYPERBALL_NN = 0.3


class _Recorder:
    """Per-tick bookkeeping of a trial: trajectory rows, formation metrics, establishment, detections."""

    def __init__(self, setup: "TrialSetup", d1: float, wind_dir: np.ndarray, dt: float):
        self.setup, self.d1, self.wind_dir = setup, d1, wind_dir
        self.rows: list[tuple] = []
        self.series: list[tuple[float, float]] = []
        self.first_detection = None
        self.t_est = None
        self.held_since = None
        self.success = False
        self.every = max(1, int(round(0.5 / dt)))  # formation metrics twice a second

    def record(self, tick: int, seen: dict, cmds: dict) -> None:
        """`seen`: robot -> (t, pose, gas, detection) at `tick`; `cmds`: robot -> Command applied."""
        setup = self.setup
        if not seen:
            return
        t = float(next(iter(seen.values()))[0])
        for r in sorted(seen):
            _t, pose, gas, det = seen[r]
            if setup.record_trajectory:
                c = cmds.get(r)
                self.rows.append((tick, _t, r, float(pose[0]), float(pose[1]), float(pose[2]),
                                  c.v if c else 0.0, c.omega if c else 0.0, float(gas), int(det)))
            if det and self.first_detection is None:
                self.first_detection = {"t_s": float(_t), "robot": r}
            if det and self.t_est is not None and t <= self.t_est + setup.time_limit_s:
                self.success = True
        if tick % self.every == 0:
            pos = np.array([seen[r][1][:2] for r in sorted(seen)])
            metrics = formation_error(pos, self.wind_dir, self.d1)
            self.series.append((t, float(metrics["error"])))
            if self.t_est is None:
                if established(metrics, pos, setup.formation, self.d1):
                    self.held_since = t if self.held_since is None else self.held_since
                    if t - self.held_since >= ESTABLISH_HOLD_S:
                        self.t_est = t
                else:
                    self.held_since = None

    def finished(self, t: float) -> bool:
        setup = self.setup
        if setup.seconds is not None:
            return t >= setup.seconds - 1e-9
        if self.t_est is None:
            return t >= setup.max_formation_s
        return t >= self.t_est + setup.time_limit_s or (self.success and setup.stop_on_success)


@dataclass
class TrialSetup:
    seed: int = 0
    formation: str = "line"  # "line" | "hyperball"
    d1_m: float | None = None  # None: the spacing law at the trial's wind speed
    world: dict = field(default_factory=dict)  # overrides merged into the swarm's WorldConfig
    release_region: tuple[float, float, float, float] | None = None  # (xmin, xmax, ymin, ymax)
    min_separation_m: float = 0.3
    upwind: bool = False  # the eq 17 up-wind sweep
    seconds: float | None = None  # fixed duration (s of sim time); None = a detection trial
    time_limit_s: float = 60.0  # detection trial: time allowed after the formation is established
    max_formation_s: float = 600.0  # detection trial: give up waiting for the formation after this
    stop_on_success: bool = True  # detection trial: end as soon as the trial has succeeded
    record_trajectory: bool = True
    control: dict = field(default_factory=dict)  # extra ControlParams fields for this trial


def deep_merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in (over or {}).items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def default_release_region(cfg: WorldConfig, n: int, d1: float) -> tuple[float, float, float, float]:
    """A compact region downwind of the source: a square of side max(0.8, 0.4 sqrt(n)) m (room for
    n robots 0.3 m apart), centred cross-wind on the source, 40% of the arena downwind of it
    (wind along +x assumed). Compact matters: eqs 12-13 act only within D2, so robots released
    farther apart than that never feel each other."""
    sx, sy = cfg.plume.source_xy
    side = max(0.8, 0.4 * math.sqrt(n))
    W, H = cfg.arena.width_m, cfg.arena.height_m
    cx = min(W - side / 2 - 0.3, sx + 0.4 * (W - sx))
    cy = min(max(sy, side / 2 + 0.3), H - side / 2 - 0.3)
    return (cx - side / 2, cx + side / 2, cy - side / 2, cy + side / 2)


def established(metrics: dict, positions: np.ndarray, formation: str, d1: float) -> bool:
    """Is the formation in place right now? (held for ESTABLISH_HOLD_S it counts as established)"""
    n = len(positions)
    if n < 2:
        return True
    if formation == "hyperball":
        dist = np.linalg.norm(positions[:, None] - positions[None, :], axis=-1)
        np.fill_diagonal(dist, np.inf)
        nn = dist.min(axis=1)
        return bool(np.all(np.abs(nn - d1) <= HYPERBALL_NN * d1))
    return bool(metrics["along_wind_spread_m"] <= LINE_SPREAD * d1 and metrics["gap_max_rel_error"] <= LINE_GAP)


def _die_with_parent() -> None:
    """In the agent child: get SIGTERM when the launcher dies, even by SIGKILL (Linux prctl)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG = 1
    except OSError:
        pass


class SimSwarm:
    """The sim server plus N agent processes. Use as a context manager."""

    def __init__(self, n_robots: int, world: WorldConfig | dict | None = None, *, law: str = "eq9",
                 seed: int = 0, swarm_id: str | None = None, endpoint: str | None = None,
                 control: dict | None = None, workdir: str | Path | None = None, quiet: bool = True,
                 start_timeout_s: float = 120.0, agent_log_level: str = "WARNING", devices: str = "sim"):
        if devices not in ("sim", "emulated"):
            raise ConfigError("--devices", devices, "must be 'sim' or 'emulated'")
        self.devices = devices
        self._closing = threading.Event()  # set by close(): a real-time run in another thread ends
        self.emulated: dict = {}  # robot id -> sim.emulators.EmulatedRobot (devices == "emulated")
        self._emu_world: World | None = None
        if not isinstance(n_robots, int) or isinstance(n_robots, bool) or not 1 <= n_robots <= 200:
            raise ConfigError("--robots", n_robots, "must be an integer from 1 to 200")
        base = world.model_dump() if isinstance(world, WorldConfig) else dict(world or {})
        WorldConfig.model_validate(base)  # fail now, with the field named
        self.base_world = base
        self.n_robots = n_robots
        self.law_name = law
        self.law = resolve_law(law)
        self.seed = seed
        self.swarm_id = check_id("swarm_id", swarm_id or f"sim{os.getpid()}")
        if endpoint is None:
            endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
        if not isinstance(endpoint, str) or not endpoint.startswith("tcp/") or ":" not in endpoint[4:]:
            raise ConfigError("--endpoint", endpoint, "must be tcp/HOST:PORT, e.g. tcp/127.0.0.1:7447")
        self.endpoint = endpoint
        self.control = dict(control or {})
        self._tmp = None
        if workdir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="swarm-sim-")
            workdir = self._tmp.name
        self.workdir = Path(workdir)
        self.quiet = quiet
        self.start_timeout_s = start_timeout_s
        self.agent_log_level = agent_log_level
        self.robot_ids = [f"r{i:02d}" for i in range(n_robots)]
        self.procs: dict[str, subprocess.Popen] = {}
        self.session = None
        self.server: SimServer | None = None
        self._trials = 0

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "SimSwarm":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        self.session = open_session(ZenohSettings(mode="router", listen=[self.endpoint], gossip=False))
        self.server = SimServer(self.session, self.swarm_id)
        agents_dir = self.workdir / "agents"
        agents_dir.mkdir(parents=True, exist_ok=True)
        if self.devices == "emulated":
            self._make_emulated_devices()
        for rid in self.robot_ids:
            self.procs[rid] = self._spawn(rid, agents_dir)
        missing = self.server.wait_for_robots(self.robot_ids, self.start_timeout_s, self._agents_running)
        if missing:
            logs = "; ".join(self._tail(agents_dir / f"{r}.log") for r in sorted(missing)[:2])
            self.close()
            raise SwarmdError(f"agents {', '.join(sorted(missing))} did not come up within "
                              f"{self.start_timeout_s:.0f} s: {logs}")

    def _make_emulated_devices(self) -> None:
        """One world in real time behind pty devices; each agent gets a hardware [driver] table."""
        from sim.emulators import EmulatedRobot

        cfg = self.world_config()
        world = World(cfg, self.seed)
        d1 = float(self.law.d1(max(float(cfg.wind.speed_mps), 1e-3)))
        world.random_release(self.robot_ids, default_release_region(cfg, self.n_robots, d1), 0.3)
        self._emu_world = world
        self.emulated = {rid: EmulatedRobot(world, rid) for rid in self.robot_ids}

    def _agent_config(self, rid: str) -> dict:
        driver = {"kind": "sim"}
        control = dict(self.control)
        if self.devices == "emulated":
            from sim.emulators import driver_config

            driver = driver_config(self.emulated[rid])
            rc = self._emu_world.cfg.robot
            control = {"robot_radius_m": rc.radius_m, "v_max_mps": rc.v_max_mps, "omega_max_rps": rc.omega_max_rps,
                       **control}
        return {
            "robot_id": rid,
            "swarm_id": self.swarm_id,
            "driver": driver,
            "law": {"name": self.law_name},
            "control": control,
            "zenoh": {"mode": "client", "connect": [self.endpoint], "gossip": False},
            "agent": {"autostart": True, "watchdog": False},
        }

    def _spawn(self, rid: str, agents_dir: Path) -> subprocess.Popen:
        cfg_path = agents_dir / f"{rid}.toml"
        cfg_path.write_text(toml_text(self._agent_config(rid)))
        logf = open(agents_dir / f"{rid}.log", "ab")
        return subprocess.Popen(
            [sys.executable, "-m", "swarmd.cli.agent_main", "--config", str(cfg_path), "--log-level", self.agent_log_level],
            stdout=logf, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent,
        )

    @staticmethod
    def _tail(path: Path) -> str:
        try:
            return path.read_text(errors="replace").strip().splitlines()[-1][-300:]
        except (OSError, IndexError):
            return "(no log)"

    def _agents_running(self) -> bool:
        return any(p.poll() is None for p in self.procs.values())

    def kill_agent(self, rid: str, sig: int = signal.SIGKILL) -> None:
        """Kill one agent process (fault tests)."""
        self.procs[rid].send_signal(sig)

    def close(self) -> None:
        self._closing.set()
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 10
        for p in self.procs.values():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.procs = {}
        for em in self.emulated.values():
            em.close()
        self.emulated = {}
        if self.server is not None:
            self.server.close()
            self.server = None
        if self.session is not None:
            self.session.close()
            self.session = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    # ------------------------------------------------------------------ trials
    def world_config(self, overrides: dict | None = None) -> WorldConfig:
        return WorldConfig.model_validate(deep_merge(self.base_world, overrides or {}))

    def run_trial(self, setup: TrialSetup, progress=None) -> dict:
        """Run one trial with the live agents; returns the outcome (see module docstring).

        `progress(world)`, if given, is called after every tick (progress bars, snapshots)."""
        if setup.formation not in ("line", "hyperball"):
            raise ConfigError("formation", setup.formation, "must be 'line' or 'hyperball'")
        if self.devices == "emulated":
            return self._run_emulated(setup, progress)
        wall0 = time.monotonic()
        cfg = self.world_config(setup.world)
        world = World(cfg, setup.seed)
        wind_speed = float(cfg.wind.speed_mps)
        d1 = float(setup.d1_m) if setup.d1_m is not None else float(self.law.d1(max(wind_speed, 1e-3)))
        ids = sorted(self.server.alive() & set(self.robot_ids))
        if not ids:
            raise SwarmdError("no live agents to run a trial with")
        region = setup.release_region or default_release_region(cfg, len(ids), d1)
        world.random_release(ids, region, setup.min_separation_m)
        srv = self.server
        srv.set_world(world)
        srv.events.clear()
        srv.lost.clear()
        self._trials += 1
        trial_id = f"{self.swarm_id}-{self._trials}"
        params = {"formation": setup.formation, "d1_m": setup.d1_m, "upwind": bool(setup.upwind),
                  "robot_radius_m": cfg.robot.radius_m, "v_max_mps": cfg.robot.v_max_mps,
                  "omega_max_rps": cfg.robot.omega_max_rps, **setup.control}
        srv.control("reset", params, trial=trial_id)
        missing = srv.wait_events("reset", trial_id, ids, 30.0)
        if missing:
            raise SwarmdError(f"agents {', '.join(sorted(missing))} did not acknowledge the trial reset")
        bad = [e for e in srv.events if e["kind"] == "fault" and e["detail"].startswith("bad_params")]
        if bad:
            raise ConfigError("control", params, bad[0]["detail"])

        wind_dir = np.array([math.cos(cfg.wind.direction_rad), math.sin(cfg.wind.direction_rad)])
        rec = _Recorder(setup, d1, wind_dir, world.dt)
        while True:
            obs = {}
            cmds = srv.tick(obs)
            rec.record(world.tick - 1, {r: (o.t, o.pose, float(o.gas), bool(o.detection)) for r, o in obs.items()}, cmds)
            if progress is not None:
                progress(world)  # after the step: world.t is the new time
            if not world.robot_ids or rec.finished(world.t):
                break
        return self._outcome(setup, rec, world, cfg, ids, region, d1, wall0, trial_id)

    def _run_emulated(self, setup: TrialSetup, progress=None) -> dict:
        """Real time: the world steps on the wall clock behind the emulated devices; the agents'
        hardware drivers read them at their own pace. Needs a fixed duration (setup.seconds)."""
        from sim.emulators.realtime import RealtimeLoop

        if setup.seconds is None or self._trials:
            raise ConfigError("--devices", "emulated", "runs one fixed-duration run (give --seconds)")
        if setup.formation != "line" or setup.d1_m is not None or setup.upwind or setup.world:
            self.server.control("params", {"formation": setup.formation, "d1_m": setup.d1_m,
                                           "upwind": bool(setup.upwind)})
        wall0 = time.monotonic()
        self._trials += 1
        world = self._emu_world
        cfg = world.cfg
        d1 = float(setup.d1_m) if setup.d1_m is not None else float(self.law.d1(max(float(cfg.wind.speed_mps), 1e-3)))
        wind_dir = np.array([math.cos(cfg.wind.direction_rad), math.sin(cfg.wind.direction_rad)])
        rec = _Recorder(setup, d1, wind_dir, world.dt)
        self.server.set_world(world)
        ems = self.emulated

        def on_step(w):
            poses, det = w.poses(), w.detections()
            gas = {r: float(w.gas.reading[i]) for i, r in enumerate(w.robot_ids)}
            rec.record(w.tick - 1, {r: (w.t, poses[r], gas[r], det[r]) for r in w.robot_ids},
                       {r: ems[r].command() for r in w.robot_ids})
            if progress is not None:
                progress(w)

        loop = RealtimeLoop(world, ems, self.session, self.swarm_id, on_step=on_step).start()
        try:
            while not rec.finished(world.t) and not self._closing.is_set():
                if not self._agents_running() and not self._closing.is_set():
                    raise SwarmdError("every agent process exited; see the logs in " + str(self.workdir / "agents"))
                time.sleep(0.05)
        finally:
            loop.stop()
        out = self._outcome(setup, rec, world, cfg, sorted(world.robot_ids), None, d1, wall0, f"{self.swarm_id}-1")
        out["late_ticks"] = loop.overruns
        return out

    def _outcome(self, setup, rec, world, cfg, ids, region, d1, wall0, trial_id) -> dict:
        srv = self.server
        wind_speed = float(cfg.wind.speed_mps)
        wind_dir = rec.wind_dir
        rows, series, first_detection, t_est, success = rec.rows, rec.series, rec.first_detection, rec.t_est, rec.success
        poses = world.poses()
        final = np.array([poses[r][:2] for r in sorted(poses)]) if poses else np.zeros((0, 2))
        final_metrics = formation_error(final, wind_dir, d1) if len(final) else None
        drops = srv.drops.total + sum(sum(s["drops"].values()) for s in srv.status.values())
        faults = sorted({f"{e['robot']}:{e['detail']}" for e in srv.events if e["kind"] == "fault"})
        return {
            "trial": trial_id,
            "seed": setup.seed,
            "robots": len(ids),
            "robot_ids": ids,
            "formation": setup.formation,
            "d1_m": d1,
            "wind": {"speed_mps": wind_speed, "direction_rad": float(cfg.wind.direction_rad)},
            "release_region": list(region) if region is not None else None,
            "established": t_est is not None,
            "time_to_formation_s": t_est,
            "first_detection": first_detection,
            "detected_within_limit": bool(success),
            "formation_error": final_metrics,
            "formation_error_series": series,
            "collisions": int(world.stats["collisions_robot"] + world.stats["collisions_obstacle"]),
            "collisions_detail": dict(world.stats),
            "dropped_messages": int(drops),
            "late_ticks": srv.late_ticks,
            "lost_robots": list(srv.lost),
            "faults": faults,
            "final_poses": [[float(x) for x in poses[r]] for r in sorted(poses)],
            "sim_seconds": float(world.t),
            "ticks": int(world.tick),
            "wall_seconds": time.monotonic() - wall0,
            "trajectory": rows,
            "events": list(srv.events),
            "world": world,
        }
