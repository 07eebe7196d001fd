"""The swarmd agent: one robot's loop, the same on hardware and in the lockstep sim.

Each period:  observe (driver) -> publish own state -> [lockstep: wait for the peers' states of
this tick] -> peers within Delta_d from the peer table -> control law -> act.

Safety, whatever the driver (each is an event on Zenoh and a log line):
* a driver fault, faults reported in the observation, or no observation for stale_sensor_s
  stop the wheels at once;
* a stalled loop (a separate watchdog thread sees no iteration for stale_sensor_s) stops them;
* e-stop on the control key stops them from the Zenoh callback itself, without waiting for the loop,
  and latches until an explicit "start";
* losing every peer holds position until one is back;
* SIGTERM (agent_main) stops the wheels before exit.
Nothing received from the network can raise out of a callback: bad messages are counted by cause.
"""

from __future__ import annotations

import json
import logging
import math
import queue
import threading
import time

import numpy as np

from swarmd.driver import STOP, Command, Driver, DriverFault, Observation, make_driver
from swarmd import keys
from swarmd.bus import open_session, publisher
from swarmd.config import AgentConfig
from swarmd.control import Controller, ControlParams
from swarmd.errors import ConfigError
from swarmd.messages import DropCounter, pack, receive_sample
from swarmd.peers import PeerTable
from swarmd.sdnotify import WatchdogFeeder, notify

log = logging.getLogger("swarmd.agent")


class Agent:
    def __init__(self, cfg: AgentConfig, session=None, driver: Driver | None = None):
        self.cfg = cfg
        self.robot = cfg.robot_id
        self.swarm = cfg.swarm_id
        self.settings = cfg.agent
        self.law = cfg.spacing_law()
        self._control_dict = dict(cfg.control)
        self.params = cfg.control_params()
        self.controller = Controller(self.params, self.law)
        self.drops = DropCounter()
        self.peers = PeerTable(self.robot, cfg.agent.peer_timeout_s, drops=self.drops)
        self._own_session = session is None
        self.session = session
        self.driver = driver
        self._control_q: queue.Queue[dict] = queue.Queue(maxsize=256)
        self.running = cfg.agent.autostart
        self.estopped = False
        self.stopping = threading.Event()
        self._seq = 0
        self._loops = 0
        self.overruns = 0
        self._last_loop = time.monotonic()
        self._faults: tuple[str, ...] = ()
        self._act_fault: str | None = None  # the cause of the last failed act(), until one succeeds
        self._detecting = False
        self._holding = False
        self._had_peers = False
        self._last_t: float | None = None
        self._last_status = -math.inf
        self._token = None
        self._subs: list = []
        self._stalled = False
        self.crashed = False
        self._watchdog_feeder = WatchdogFeeder()  # honours WATCHDOG_USEC / WATCHDOG_PID

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        if self.session is None:
            self.session = open_session(self.cfg.zenoh)
        s = self.session
        if self.driver is None:
            self.driver = make_driver(self.cfg.driver, s, self.swarm, self.robot, self.drops)
        self._pub_state = publisher(s, keys.state(self.swarm, self.robot))
        self._pub_event = publisher(s, keys.event(self.swarm, self.robot))
        self._pub_status = publisher(s, keys.status(self.swarm, self.robot), drop=True)
        self._subs.append(s.declare_subscriber(keys.state_all(self.swarm), self._on_state))
        self._subs.append(s.declare_subscriber(keys.control(self.swarm), self._on_control))
        self._subs.append(s.declare_subscriber(keys.robot_control(self.swarm, self.robot), self._on_control))
        self._subs.append(
            s.liveliness().declare_subscriber(keys.liveliness_all(self.swarm), self._on_token, history=True)
        )
        self.driver.open()
        # The token goes last: whoever sees it may rely on our subscriptions being in place.
        self._token = s.liveliness().declare_token(keys.liveliness(self.swarm, self.robot))
        if not self.driver.lockstep:
            threading.Thread(target=self._watchdog, name="swarmd-watchdog", daemon=True).start()
        self._notify("READY=1")
        log.info("agent %s/%s up (driver %s)", self.swarm, self.robot, self.cfg.driver.get("kind"))

    def close(self) -> None:
        """Stop the wheels first, then say goodbye and release everything. Idempotent."""
        self.stopping.set()
        if self.driver is not None:
            self.driver.stop()
        self._notify("STOPPING=1")
        try:
            self._publish_status(force=True)
            self.event("shutdown", "")
        except Exception:
            pass
        for ent in [*self._subs, self._token]:
            try:
                if ent is not None:
                    ent.undeclare()
            except Exception:
                pass
        self._subs, self._token = [], None
        if self.driver is not None:
            self.driver.close()
        if self._own_session and self.session is not None:
            try:
                self.session.close()
            except Exception:
                pass
            self.session = None

    # ------------------------------------------------------------------ Zenoh callbacks
    def _on_state(self, sample) -> None:
        st = receive_sample("state", sample, self.drops)
        if st is None:
            return
        if keys.robot_of(str(sample.key_expr)) != st["robot"]:
            self.drops.add("state:key_mismatch")  # a robot may only speak for itself
            return
        self.peers.update(st)

    def _on_token(self, sample) -> None:
        robot = keys.robot_of(str(sample.key_expr))
        if robot is None or str(sample.key_expr) != keys.liveliness(self.swarm, robot):
            return
        import zenoh

        alive = sample.kind == zenoh.SampleKind.PUT
        if self.peers.token(robot, alive):
            self.event("peer_joined" if alive else "peer_lost", robot)

    def _on_control(self, sample) -> None:
        msg = receive_sample("control", sample, self.drops)
        if msg is None:
            return
        if msg["cmd"] == "estop":
            # Act here, on the Zenoh thread: the loop may be blocked in observe() for a period.
            self.estopped = True
            if self.driver is not None:
                self.driver.stop()
            log.warning("E-STOP received")
        try:
            self._control_q.put_nowait(msg)
        except queue.Full:
            self.drops.add("control:queue_full")

    # ------------------------------------------------------------------ outputs
    def event(self, kind: str, detail: str = "", t: float | None = None) -> None:
        log.info("event %s %s", kind, detail)
        if self.session is None:
            return
        try:
            self._pub_event.put(
                pack("event", {"robot": self.robot, "t": float(self._last_t or 0.0) if t is None else t,
                               "kind": kind, "detail": str(detail)[:1024]})
            )
        except Exception:
            self.drops.add("event:send_failed")

    def _publish_state(self, obs: Observation) -> None:
        self._seq += 1
        body = {
            "robot": self.robot,
            "seq": self._seq,
            "tick": -1 if obs.tick is None else int(obs.tick),
            "t": float(obs.t),
            "pose": [float(x) for x in obs.pose],
            "wind": [float(x) for x in obs.wind] if np.all(np.isfinite(obs.wind)) else [0.0, 0.0],
            "gas": float(obs.gas) if math.isfinite(obs.gas) else 0.0,
            "detection": bool(obs.detection),
        }
        self._pub_state.put(pack("state", body))

    def _publish_status(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_status < 1.0:
            return
        self._last_status = now
        drops = self.drops.snapshot()
        body = {"robot": self.robot, "t": float(self._last_t or 0.0), "running": bool(self.running),
                "estop": bool(self.estopped), "overruns": self.overruns, "loops": self._loops, "drops": drops}
        try:
            self._pub_status.put(pack("status", body))
        except Exception:
            pass

    @staticmethod
    def _notify(state: str) -> None:
        notify(state)  # no-op without $NOTIFY_SOCKET; never raises

    # ------------------------------------------------------------------ control messages
    def _apply_control(self) -> None:
        while True:
            try:
                msg = self._control_q.get_nowait()
            except queue.Empty:
                return
            cmd, trial = msg["cmd"], msg.get("trial") or ""
            if cmd == "estop":
                self.event("estop", trial)
            elif cmd == "start":
                self.estopped = False
                self.running = True
                self.event("start", trial)
            elif cmd == "stop":
                self.running = False
                self.driver.stop()
                self.event("stop", trial)
            elif cmd in ("params", "reset"):
                if msg["params"]:
                    self._set_params(msg["params"], trial)
                if cmd == "reset":
                    self.controller.reset()
                    self.peers.clear()
                    flush = getattr(self.driver, "flush", None)
                    if flush:
                        flush()
                    self._detecting = self._holding = self._had_peers = False
                    self._last_t = None
                    self.event("reset", trial)

    def _set_params(self, changes: dict, trial: str = "") -> None:
        new = {**self._control_dict, **changes}
        try:
            params = ControlParams.from_dict(new, origin="control")
            params.check_law(self.law)
        except ConfigError as exc:
            self.event("fault", f"bad_params[{trial}]: {exc}" if trial else f"bad_params: {exc}")
            self.drops.add("control:bad_params")
            return
        self._control_dict, self.params = new, params
        self.controller = Controller(params, self.law)
        self.event("params", json.dumps(changes, sort_keys=True))

    # ------------------------------------------------------------------ the loop
    def _watchdog(self) -> None:
        """Stop the wheels when the control loop stops iterating (hardware only)."""
        limit = self.settings.stale_sensor_s
        while not self.stopping.wait(limit / 4):
            late = time.monotonic() - self._last_loop
            if late > limit and not self._stalled:
                self._stalled = True
                self.driver.stop()
                self.event("fault", f"loop_stalled: no iteration for {late:.2f} s")

    def _set_faults(self, faults: tuple[str, ...]) -> None:
        if faults == self._faults:
            return
        new = sorted(set(faults) - set(self._faults))
        cleared = sorted(set(self._faults) - set(faults))
        self._faults = faults
        for f in new:
            self.event("fault", f)
        for f in cleared:
            self.event("fault_cleared", f)

    def step(self, timeout: float) -> Observation | None:
        """One loop iteration. Returns the observation handled, or None (no observation)."""
        self._apply_control()
        d = self.driver
        try:
            obs = d.observe(timeout)
        except TimeoutError as exc:
            if not d.lockstep:  # in lockstep the world is paused, not broken
                d.stop()
                self._set_faults(("stale:observe",))
                log.debug("%s", exc)
            self._publish_status()  # once a second even while no observation comes
            return None
        except DriverFault as exc:
            d.stop()
            self._set_faults((exc.cause,))
            return None
        now = time.monotonic()
        period = 1.0 / self.settings.rate_hz
        if not d.lockstep and now - self._last_loop > self.settings.overrun_factor * period and self._loops:
            self.overruns += 1
        self._last_loop = now
        self._stalled = False
        self._loops += 1
        self._set_faults(tuple(obs.faults) + ((self._act_fault,) if self._act_fault else ()))
        try:
            self._publish_state(obs)
        except Exception:
            self.drops.add("state:send_failed")

        if obs.detection and not self._detecting:
            self.event("detection", f"gas={obs.gas:.4g}", t=obs.t)
        elif not obs.detection and self._detecting:
            self.event("detection_lost", "", t=obs.t)
        self._detecting = bool(obs.detection)

        tick = obs.tick if d.lockstep else None
        if d.lockstep:
            self._lockstep_barrier(obs)
        else:
            for r in self.peers.expire(now):
                self.event("peer_lost", f"{r} (timeout)")

        dt = period if self._last_t is None else obs.t - self._last_t
        if not (math.isfinite(dt) and dt > 0):
            dt = period
        dt = min(dt, 5 * period)
        self._last_t = obs.t

        cmd: Command = STOP
        delta_d = self.controller.delta_d_m(float(np.hypot(*obs.wind)) if np.all(np.isfinite(obs.wind)) else 0.0)
        ids, nb = self.peers.neighbours(obs.pose, delta_d, tick)
        n_peers = len(self.peers.states(tick))  # heard from, near or far
        self._had_peers |= n_peers > 0
        alone = self._had_peers and n_peers == 0 and self.settings.hold_when_alone
        if alone != self._holding:
            self._holding = alone
            self.event("hold" if alone else "resume", "every peer lost" if alone else f"{n_peers} peers")
        if self._faults:
            d.stop()
        elif self.running and not self.estopped and not self._holding:
            cmd, _diag = self.controller.step(obs, nb, dt)
        try:
            d.act(cmd)
            if self._act_fault:
                self._act_fault = None  # a command went through again: cleared at the next observation
        except DriverFault as exc:  # e.g. the serial port went away mid-write
            d.stop()
            self._act_fault = exc.cause
            self._set_faults(tuple(obs.faults) + (exc.cause,))
            return obs
        if not d.lockstep or obs.tick % max(1, int(self.settings.rate_hz)) == 0:
            self._publish_status()
        if self.settings.watchdog and not d.lockstep:
            self._watchdog_feeder.tick()  # only after a full, healthy iteration
        return obs

    def _lockstep_barrier(self, obs: Observation) -> None:
        """Wait for this tick's states of exactly the run's members the world holds (the roster the
        sim server sends), or, without a roster, for swarm_size - 1 peers."""
        members = obs.extra.get("members") if isinstance(obs.extra, dict) else None
        if members is not None:
            if self.peers.members != frozenset(members):
                self.peers.set_members(members)
            self.peers.wait_tick(obs.tick, members, self.settings.lockstep_peer_wait_s)
        else:
            self.peers.wait_tick(obs.tick, max(0, int(obs.swarm_size or 0) - 1), self.settings.lockstep_peer_wait_s)

    def run(self) -> None:
        timeout = 0.2 if self.driver.lockstep else self.settings.stale_sensor_s
        while not self.stopping.is_set():
            try:
                self.step(timeout)
            except ConfigError as exc:  # e.g. a driver handing over a malformed observation
                self.driver.stop()
                self._set_faults(("bad_observation",))
                log.error("%s", exc)
            except BaseException:
                self.driver.stop()  # wheels first; then let the process die (systemd restarts it)
                self.crashed = True
                log.exception("control loop crashed")
                self.stopping.set()
                raise
