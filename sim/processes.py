"""The processes engine: one real `swarmd` agent process per robot around one lockstep sim server.

    with SimSwarm(n_robots=10, world={"wind": {"speed_mps": 5}}, seed=1) as swarm:
        outcome = swarm.run_trial(TrialSetup(seed=1, seconds=120))

This process is the sim server and the Zenoh router (mode "router" on an explicit loopback
endpoint); each agent is the swarmd daemon with a generated TOML config, a client of that router
(sim/agents.py). It is the system that runs on robot laptops, so the demo, the integration and
the fault tests use it; the batch engine (sim/batch.py) stands in for it where speed matters,
and tests/sim/test_engine_parity.py keeps the two equal.

Agents are reused across trials: a trial starts with a "reset" control message carrying the
trial's control parameters (sim/trial.py), acknowledged by every agent with a "reset" event.
"""

from __future__ import annotations

import logging
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from sim.agents import AgentProcesses, agent_config
from sim.agents import agents_per_process as agents_per_process_of
from sim.config import WorldConfig
from sim.server import SimServer
from sim.trial import (TrialRecorder, TrialSetup, cell_size, nominal_d1, place_robots, release_region, trial_params,
                       wind_direction)
from sim.world import World
from swarmd.bus import open_session
from swarmd.config import deep_merge
from swarmd.errors import ConfigError, SwarmdError
from swarmd.keys import check_id
from swarmd.law import resolve_law
from swarmd.zenoh_config import ZenohSettings, free_tcp_port

log = logging.getLogger("sim.processes")

#: the most agent processes one machine is asked to run
MAX_ROBOTS = 300


#: how long a trial's reset waits for every robot's answer, and how often it is re-sent meanwhile
RESET_TIMEOUT_S = 30.0
RESET_RESEND_S = 2.0


class SimSwarm:
    """The sim server plus N agent processes. Use as a context manager."""

    engine = "processes"

    def __init__(self, n_robots: int, world: WorldConfig | dict | None = None, *, law: str = "eq9",
                 seed: int = 0, swarm_id: str | None = None, endpoint: str | None = None,
                 control: dict | None = None, workdir: str | Path | None = None, quiet: bool = True,
                 start_timeout_s: float = 120.0, agent_log_level: str = "WARNING",
                 agents_per_process: int | str | None = 1, scoped: bool = True, cell_m: float | None = None):
        self._closing = threading.Event()  # set by close(): a real-time run in another thread ends
        if not isinstance(n_robots, int) or isinstance(n_robots, bool) or not 1 <= n_robots <= MAX_ROBOTS:
            raise ConfigError("--robots", n_robots, f"must be an integer from 1 to {MAX_ROBOTS} for the processes engine")
        base = world.model_dump() if isinstance(world, WorldConfig) else dict(world or {})
        WorldConfig.model_validate(base)  # fail now, with the field named
        self.base_world = base
        self.n_robots = n_robots
        self.law_name = law
        self.law = resolve_law(law)
        self.seed = seed
        self.swarm_id = check_id("--swarm", swarm_id or f"sim{os.getpid()}")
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
        self.agents = AgentProcesses(self.workdir / "agents", agent_log_level)
        self.agents_per_process = agents_per_process_of(n_robots, agents_per_process)
        self.scoped = bool(scoped)
        self.cell_m = self._cell_size(cell_m)
        self.robot_ids = [f"r{i:02d}" for i in range(n_robots)]
        self.session = None
        self.server: SimServer | None = None
        self._trials = 0

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "SimSwarm":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def procs(self):
        return self.agents.procs

    def start(self) -> None:
        self.session = open_session(ZenohSettings(mode="router", listen=[self.endpoint], gossip=False))
        self.server = SimServer(self.session, self.swarm_id)
        self._before_agents()
        m = self.agents_per_process
        for k in range(0, len(self.robot_ids), m):
            group = self.robot_ids[k : k + m]
            self.agents.spawn_group({rid: self.agent_config(rid) for rid in group})
        # stop waiting as soon as an awaited agent's process has died (killed or crashed at start)
        missing = self.server.wait_for_robots(self.robot_ids, self.start_timeout_s,
                                              lambda: all(self.agents.alive(r) for r in self.robot_ids))
        if missing:
            dead = sorted(r for r in self.robot_ids if not self.agents.alive(r))
            logs = "; ".join(self.agents.tail(r) for r in (dead or sorted(missing))[:2])
            self.close()
            why = f"exited at start ({', '.join(dead)})" if dead else f"did not come up within {self.start_timeout_s:.0f} s"
            raise SwarmdError(f"agents {', '.join(sorted(missing))} {why}: {logs}")

    def _before_agents(self) -> None:
        """Hook for the emulated-devices swarm (devices must exist before the agents open them)."""

    def _cell_size(self, cell_m: float | None) -> float:
        return cell_size(self.control, WorldConfig.model_validate(self.base_world), self.law, cell_m)

    def agent_config(self, rid: str) -> dict:
        return agent_config(rid, self.swarm_id, self.endpoint, self.law_name, self.control,
                            agent={"scoped": self.scoped, "cell_m": self.cell_m})

    def kill_agent(self, rid: str, sig=None) -> None:
        """Kill the process of one agent (fault tests; it takes the agents it hosts with it)."""
        import signal

        self.agents.kill(rid, signal.SIGKILL if sig is None else sig)

    def close(self) -> None:
        self._closing.set()
        self.agents.close()
        self._after_agents()
        if self.server is not None:
            self.server.close()
            self.server = None
        if self.session is not None:
            self.session.close()
            self.session = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def _after_agents(self) -> None:
        """Hook for the emulated-devices swarm (close the devices after the agents)."""

    # ------------------------------------------------------------------ trials
    def world_config(self, overrides: dict | None = None) -> WorldConfig:
        return WorldConfig.model_validate(deep_merge(self.base_world, overrides or {}))

    def run_trial(self, setup: TrialSetup, progress=None) -> dict:
        """Run one trial with the live agents; returns the outcome (sim/trial.py).

        `progress(world)`, if given, is called after every tick (progress bars, snapshots)."""
        setup.check()
        wall0 = time.monotonic()
        cfg = self.world_config(setup.world)
        world = World(cfg, setup.seed)
        d1 = nominal_d1(setup, cfg, self.law)
        ids = sorted(self.server.alive() & set(self.robot_ids))
        if not ids:
            raise SwarmdError("no live agents to run a trial with")
        region = None if setup.initial_poses is not None else (setup.release_region or release_region(cfg, len(ids)))
        place_robots(world, setup, ids, region)
        srv = self.server
        srv.set_world(world)
        self._drops_before = self._drops_now()
        self._trials += 1
        trial_id = f"{self.swarm_id}-{self._trials}"
        params = trial_params(setup, cfg)
        # the reset is re-sent every RESET_RESEND_S until every robot has answered: with hundreds of
        # agents starting at once, a robot's control subscription can reach the router after its
        # token, and a control message published in between is not delivered to it
        deadline = time.monotonic() + RESET_TIMEOUT_S
        missing = set(ids)
        while missing and time.monotonic() < deadline:
            srv.control("reset", params, trial=trial_id)
            missing = srv.wait_events("reset", trial_id, ids, min(RESET_RESEND_S, max(0.0, deadline - time.monotonic())))
        if missing:
            raise SwarmdError(f"agents {', '.join(sorted(missing))} did not acknowledge the trial reset")
        bad = srv.events_of("fault", f"bad_params[{trial_id}]")  # from this trial's members only
        if bad:
            raise ConfigError("control", params, bad[0]["detail"])

        not_primed = srv.prime()
        if not_primed:
            raise SwarmdError(f"agents {', '.join(sorted(not_primed))} did not answer the trial's priming round")
        rec = TrialRecorder(setup, ids, d1, wind_direction(cfg), world.dt)
        index = {r: k for k, r in enumerate(ids)}
        while True:
            obs: dict = {}
            cmds = srv.tick(obs)
            poses = np.full((len(ids), 3), np.nan)
            gas = np.zeros(len(ids))
            det = np.zeros(len(ids), dtype=bool)
            cmd = np.zeros((len(ids), 2))
            t = world.t - world.dt
            for r, o in obs.items():
                k = index[r]
                poses[k], gas[k], det[k], t = o.pose, o.gas, o.detection, o.t
                c = cmds.get(r)
                if c is not None:
                    cmd[k] = (c.v, c.omega)
            rec.record(world.tick - 1, t, poses, gas, det, cmd)
            if progress is not None:
                progress(world)  # after the step: world.t is the new time
            if not world.robot_ids or rec.finished(world.t):
                break
        return self._outcome(rec, world, cfg, region, wall0, trial_id)

    def _drops_now(self) -> int:
        """Messages dropped so far by the server and by every member (the agents count for life)."""
        srv = self.server
        return srv.drops.total + sum(sum(s["drops"].values()) for s in srv.status.values())

    def _outcome(self, rec: TrialRecorder, world: World, cfg: WorldConfig, region, wall0: float,
                 trial_id: str, late_ticks: int | None = None) -> dict:
        srv = self.server
        poses = world.poses()
        final = np.array([poses[r] for r in sorted(poses)]).reshape(-1, 3)
        drops = max(0, self._drops_now() - getattr(self, "_drops_before", 0))  # this trial's only
        faults = sorted({f"{e['robot']}:{e['detail']}" for e in srv.events if e["kind"] == "fault"})
        out = rec.outcome(engine=self.engine, cfg=cfg, final_poses=final, region=region, trial_id=trial_id,
                          sim_seconds=world.t, ticks=world.tick, wall0=wall0, collisions=world.stats,
                          drops=drops, late_ticks=srv.late_ticks if late_ticks is None else late_ticks,
                          lost=srv.lost, faults=faults, events=srv.events, world=world)
        d = srv.delivery
        out["delivery"] = ({"states_per_agent_tick": d["heard"] / d["reports"],
                            "neighbours_per_agent_tick": d["near"] / d["reports"], "reports": d["reports"]}
                           if d["reports"] else None)
        return out
