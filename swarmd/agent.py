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
* with a heartbeat timeout (hardware default 1 s), no fresh heartbeat within it stops them
  (fault "heartbeat_lost"); a heartbeat carrying an e-stop this robot missed e-stops it;
* a driver that fails to open leaves the agent up and visible but degraded: its token is
  declared, the fault is in its status and events, the wheels stay stopped, the driver is
  retried every driver_retry_s (docs/deploy.md, "Degraded boot");
* a robot that does not know its pose (fault "no_pose_fix") neither moves nor publishes state;
* SIGTERM (agent_main) stops the wheels before exit.
Control messages and pose fixes that carry an `id` are acknowledged on robots/<me>/ack: applied
once, acknowledged every time they arrive (docs/protocol.md#ack).
Nothing received from the network can raise out of a callback: bad messages are counted by cause.
"""

from __future__ import annotations

import json
import logging
import math
import queue
import threading
import time
from collections import Counter, OrderedDict

import numpy as np

from swarmd.driver import STOP, Command, Driver, DriverFault, Observation, make_driver
from swarmd import keys
from swarmd.bus import open_session, publisher
from swarmd.config import AgentConfig
from swarmd.control import Controller, ControlParams
from swarmd.errors import ConfigError
from swarmd.heartbeat import HeartbeatMonitor
from swarmd.messages import FAULT_HEARTBEAT_LOST, FAULT_NO_POSE_FIX, DropCounter, pack, receive_own, receive_sample
from swarmd.peers import PeerTable
from swarmd.scope import MARGIN_M, Scope, cell_of, check_cell_size
from swarmd.sdnotify import WatchdogFeeder, notify

log = logging.getLogger("swarmd.agent")

#: peer_joined / peer_lost events (from liveliness tokens) are published while the agent knows at
#: most this many live robots. Beyond that every token change of every robot would be an event of
#: every agent: O(N^2) messages (a 300-robot swarm starting: 90 000), a storm that delays every
#: other event, the trial's reset acknowledgements among them. They are logged (debug) instead.
PEER_EVENTS_MAX = 64

#: at most one clock_skew event per message kind this often (s); every message is counted
CLOCK_SKEW_EVENT_EVERY_S = 60.0
#: battery fields a base may report in Observation.extra (drivers/roomba/base.py battery())
_BATTERY_FIELDS = ("voltage_v", "current_a", "charge_mah", "capacity_mah", "charging_state")


class AckLedger:
    """Control and pose-fix ids this agent has seen: pending (queued) or done (with its ack).
    Bounded; the oldest are forgotten first. Thread-safe (Zenoh callbacks and the loop)."""

    def __init__(self, size: int = 1024):
        self._size = size
        self._lock = threading.Lock()
        self._ids: OrderedDict[str, dict | None] = OrderedDict()

    def state(self, cid: str) -> tuple[str | None, dict | None]:
        """("done", ack), ("pending", None) or (None, None) for an unknown id."""
        with self._lock:
            if cid not in self._ids:
                return None, None
            ack = self._ids[cid]
            return ("pending", None) if ack is None else ("done", ack)

    def pend(self, cid: str) -> None:
        self._put(cid, None)

    def finish(self, cid: str, ack: dict) -> dict:
        self._put(cid, ack)
        return ack

    def forget(self, cid: str) -> None:
        with self._lock:
            self._ids.pop(cid, None)

    def _put(self, cid: str, ack: dict | None) -> None:
        with self._lock:
            self._ids[cid] = ack
            self._ids.move_to_end(cid)
            while len(self._ids) > self._size:
                self._ids.popitem(last=False)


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
        # scoped subscriptions (swarmd/scope.py): the cell grid, my subscribed cells, the census
        self.scoped = bool(cfg.agent.scoped)
        self.cell_m = check_cell_size(cfg.agent.cell_m if cfg.agent.cell_m is not None else self.params.delta_d_min_m,
                                      self.params.delta_d_min_m)
        self.scope = Scope(self.cell_m)
        self._cell_subs: dict = {}  # cell -> subscriber
        self._cell_pubs: OrderedDict = OrderedDict()  # cell -> publisher of my state there
        self._state_cell: tuple[int, int] | None = None  # the cell my last state went to
        self._census: dict[int, dict] = {}
        self._census_cond = threading.Condition()
        self.delivery = {"heard": 0, "near": 0, "ticks": 0}  # states received / neighbours, per tick summed
        self._reset_trial = ""  # the trial id of the last reset applied (a repeated one is only answered)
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
        # protocol 2: acknowledgements, heartbeat, degraded boot, clock checks, richer status
        self.driver_kind = str(cfg.driver.get("kind"))
        self.heartbeat_timeout_s = cfg.agent.heartbeat_timeout(self.driver_kind)
        # Heartbeats are judged (stale, late, e-stop latch) even when not required for motion.
        self.heartbeat = HeartbeatMonitor(self.heartbeat_timeout_s or 1.0)
        self.ledger = AckLedger()
        self._skew: Counter[str] = Counter()
        self._skew_event_at: dict[str, float] = {}
        self._skew_lock = threading.Lock()
        self.driver_open = False
        self._open_fault: tuple[str, str] | None = None  # (cause, detail) of the last failed open()
        self._next_open = 0.0
        self._last_wind_rx: float | None = None
        self._last_extra: dict = {}
        self._moving_allowed = False
        self._act_lock = threading.Lock()  # an e-stop's wheel stop and the loop's act() never interleave

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        if self.session is None:
            self.session = open_session(self.cfg.zenoh)
        s = self.session
        if self.driver is None:
            self.driver = make_driver(self.cfg.driver, s, self.swarm, self.robot, self.drops)
        self._pub_event = publisher(s, keys.event(self.swarm, self.robot))
        self._pub_status = publisher(s, keys.status(self.swarm, self.robot), drop=True)
        self._pub_ack = publisher(s, keys.ack(self.swarm, self.robot), high=True)
        if self.scoped:
            if self.driver.lockstep:
                self._subs.append(s.declare_subscriber(keys.sim_census(self.swarm), self._on_census))
        else:
            self._pub_state = publisher(s, keys.state(self.swarm, self.robot))
            self._subs.append(s.declare_subscriber(keys.state_all(self.swarm), self._on_state))
        self._subs.append(s.declare_subscriber(keys.control(self.swarm), self._on_control))
        self._subs.append(s.declare_subscriber(keys.robot_control(self.swarm, self.robot), self._on_control))
        self._subs.append(
            s.liveliness().declare_subscriber(keys.liveliness_all(self.swarm), self._on_token, history=True)
        )
        self._declare_protocol2_subscriptions(s)
        self._open_driver()  # a failure leaves us up, degraded (never raises DriverFault)
        # The token goes last: whoever sees it may rely on our subscriptions being in place.
        self._token = s.liveliness().declare_token(keys.liveliness(self.swarm, self.robot))
        if not self.driver.lockstep:
            threading.Thread(target=self._watchdog, name="swarmd-watchdog", daemon=True).start()
        missing = self._missing_devices()
        if not missing:
            self._notify("READY=1")
            log.info("agent %s/%s up (driver %s)", self.swarm, self.robot, self.driver_kind)
        else:
            self._notify(f"READY=1\nSTATUS=degraded: {missing}"[:400])
            log.warning("agent %s/%s up (driver %s) DEGRADED: %s; wheels stopped, retrying",
                        self.swarm, self.robot, self.driver_kind, missing)
        self._publish_status(force=True)

    def _missing_devices(self) -> str:
        """What is missing at start, for systemd's STATUS and the journal ('' when nothing): the
        driver's failed open(), or the devices its health() reports missing (they retry themselves)."""
        if not self.driver_open:
            cause, detail = self._open_fault
            return f"{cause}: {detail}; retrying every {self.settings.driver_retry_s:g} s"
        health = self._health()
        devices, errors = health.get("devices"), health.get("errors") or {}
        if not isinstance(devices, dict):
            return ""
        gone = [f"{name} {state}" + (f" ({errors[name]})" if isinstance(errors, dict) and errors.get(name) else "")
                for name, state in devices.items() if state in ("missing", "reconnecting")]
        return "; ".join(gone)

    def _declare_protocol2_subscriptions(self, s) -> None:
        """Heartbeat, pose fixes and the wind (for its clock check and age in status)."""
        self._subs.append(s.declare_subscriber(keys.heartbeat(self.swarm), self._on_heartbeat))
        self._subs.append(s.declare_subscriber(keys.pose_fix(self.swarm, self.robot), self._on_pose_fix))
        self._subs.append(s.declare_subscriber(keys.wind(self.swarm), self._on_wind))

    def _open_driver(self) -> bool:
        """Open the driver; on failure record the fault (event, status), keep the wheels stopped
        and schedule a retry. Returns whether the driver is open."""
        try:
            self.driver.open()
        except DriverFault as exc:
            cause, detail = exc.cause, exc.detail or str(exc)
        except Exception as exc:  # a device failing at start in a way its driver did not foresee
            cause, detail = "open_failed", f"{type(exc).__name__}: {exc}"
        else:
            if self._open_fault is not None:
                log.warning("driver opened after %s", self._open_fault[0])
            self.driver_open, self._open_fault = True, None
            return True
        self.driver.stop()
        if self._open_fault is None or self._open_fault[0] != cause:
            log.error("driver open failed: %s: %s (retrying every %g s)", cause, detail, self.settings.driver_retry_s)
        self._open_fault = (cause, str(detail)[:200])
        self._next_open = time.monotonic() + self.settings.driver_retry_s
        self._set_faults((cause,) + self._agent_faults(time.monotonic()))
        return False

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
        for ent in [*self._subs, *self._cell_subs.values(), *self._cell_pubs.values(), self._token]:
            try:
                if ent is not None:
                    ent.undeclare()
            except Exception:
                pass
        self._subs, self._token = [], None
        self._cell_subs, self._cell_pubs = {}, {}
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
        st = receive_own("state", sample, self.drops)
        if st is None:
            return
        self.peers.update(st, cell=keys.cell_of_key(str(sample.key_expr)))

    def _on_census(self, sample) -> None:
        msg = receive_sample("census", sample, self.drops)
        if msg is None:
            return
        tick, cells = msg["tick"], msg["cells"]
        with self._census_cond:
            self._census[tick] = cells
            while len(self._census) > 8:  # keep the newest few ticks
                del self._census[min(self._census)]
            self._census_cond.notify_all()

    def _on_token(self, sample) -> None:
        robot = keys.robot_of(str(sample.key_expr))
        if robot is None or str(sample.key_expr) != keys.liveliness(self.swarm, robot):
            return
        import zenoh

        alive = sample.kind == zenoh.SampleKind.PUT
        if self.peers.token(robot, alive):
            if self.peers.alive_count() <= PEER_EVENTS_MAX:
                self.event("peer_joined" if alive else "peer_lost", robot)
            else:
                log.debug("%s %s", "peer_joined" if alive else "peer_lost", robot)

    def _on_control(self, sample) -> None:
        msg = receive_sample("control", sample, self.drops)
        if msg is None:
            return
        cid = msg["id"]
        if cid is not None:
            seen, ack = self.ledger.state(cid)
            if seen == "done":  # a re-send: applied once, acknowledged every time
                self._send_ack(ack)
                return
            if seen == "pending":  # queued; its ack follows once it is applied
                return
        self._check_clock("control", msg["t"])
        if msg["cmd"] == "estop":
            # Act here, on the Zenoh thread: the loop may be blocked in observe() for a period.
            self._estop_now("E-STOP received")
            if cid is not None:
                self._send_ack(self.ledger.finish(cid, self._ack_body(cid, "estop", True, "")))
        elif cid is not None:
            self.ledger.pend(cid)
        try:
            self._control_q.put_nowait(msg)
        except queue.Full:
            self.drops.add("control:queue_full")
            if cid is not None and msg["cmd"] != "estop":
                self.ledger.forget(cid)  # not applied: a re-send gets another chance

    def _estop_now(self, why: str) -> None:
        # Under the act lock: once this returns (and the ack goes out) no motion command follows.
        with self._act_lock:
            self.estopped = True
            if self.driver is not None:
                self.driver.stop()
        log.warning("%s", why)

    def _on_heartbeat(self, sample) -> None:
        hb = receive_sample("heartbeat", sample, self.drops)
        if hb is None:
            return
        verdict = self.heartbeat.offer(hb)
        if verdict != "fresh":
            self.drops.add(f"heartbeat:{verdict}")  # neither stops nor starts anyone
            return
        self._check_clock("heartbeat", hb["t"], hb["source"])  # fresh ones only: a replay's t is old
        eid = hb["estop"]
        if eid is not None and self.ledger.state(eid)[0] is None:
            # An e-stop this robot never saw (its link was down when it went out): apply it now.
            self._estop_now(f"E-STOP {eid} learnt from the heartbeat of {hb['source']}")
            self._send_ack(self.ledger.finish(eid, self._ack_body(eid, "estop", True, f"via heartbeat of {hb['source']}")))
            try:
                self._control_q.put_nowait({"cmd": "estop", "trial": f"via heartbeat of {hb['source']}",
                                            "params": {}, "id": eid})
            except queue.Full:
                self.drops.add("control:queue_full")

    def _on_pose_fix(self, sample) -> None:
        fix = receive_sample("pose_fix", sample, self.drops)
        if fix is None:
            return
        cid = fix["id"]
        if cid is not None:
            seen, ack = self.ledger.state(cid)
            if seen == "done":
                self._send_ack(ack)
                return
        self._check_clock("pose_fix", fix["t"], fix["source"] or "")
        apply = getattr(self.driver, "apply_pose_fix", None)
        if apply is None:
            ok, detail = False, f"driver kind {self.driver_kind!r} takes no pose fixes"
        else:
            try:
                apply(fix["pose"])
                ok, detail = True, ""
            except (ConfigError, DriverFault) as exc:
                ok, detail = False, str(exc)
        if ok:
            x, y, th = fix["pose"]
            self.event("pose_fix", f"x={x:.3f} y={y:.3f} theta={th:.3f} from {fix['source'] or '?'}")
        else:
            self.drops.add("pose_fix:refused")
        if cid is not None:
            self._send_ack(self.ledger.finish(cid, self._ack_body(cid, "pose_fix", ok, detail)))

    def _on_wind(self, sample) -> None:
        msg = receive_sample("wind", sample, self.drops)
        if msg is None:
            return
        self._check_clock("wind", msg["t"], msg["source"] or "")
        self._last_wind_rx = time.monotonic()

    def _check_clock(self, kind: str, t: float, source: str = "") -> None:
        """Count (and report, at most once a minute per kind) a wall-clock `t` implausibly far
        from ours. The message is still used: freshness never depends on synchronised clocks."""
        limit = self.settings.clock_skew_max_s
        if not limit or not t:  # off, or no timestamp given (t = 0)
            return
        off = t - time.time()
        if abs(off) <= limit:
            return
        now = time.monotonic()
        with self._skew_lock:
            self._skew[kind] += 1
            due = now - self._skew_event_at.get(kind, -math.inf) >= CLOCK_SKEW_EVENT_EVERY_S
            if due:
                self._skew_event_at[kind] = now
        if due:
            self.event("clock_skew", f"{kind} from {source or '?'}: its t is {off:+.1f} s from this robot's clock "
                                     f"(limit {limit:g} s; is chrony running?)")

    def _ack_body(self, cid: str, cmd: str, ok: bool, detail: str) -> dict:
        return {"robot": self.robot, "t": time.time(), "id": cid, "cmd": cmd, "ok": bool(ok),
                "detail": str(detail)[:256]}

    def _send_ack(self, body: dict) -> None:
        if self.session is None:
            return
        try:
            self._pub_ack.put(pack("ack", dict(body, t=time.time())))
        except Exception:
            self.drops.add("ack:send_failed")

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
        payload = pack("state", body)
        if not self.scoped:
            self._pub_state.put(payload)
            return
        cell = cell_of(float(obs.pose[0]), float(obs.pose[1]), self.cell_m)
        self._state_cell = cell
        pub = self._cell_pubs.get(cell)
        if pub is None:
            if len(self._cell_pubs) >= 8:  # keep the publishers of the last few cells stood in
                old_cell = next(iter(self._cell_pubs))
                self._cell_pubs.pop(old_cell).undeclare()
            pub = self._cell_pubs[cell] = publisher(self.session, keys.state_in_cell(self.swarm, self.robot, cell))
        pub.put(payload)

    def _publish_status(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_status < 1.0:
            return
        self._last_status = now
        try:
            self._pub_status.put(pack("status", self.status_body(now)))
        except Exception:
            pass

    def status_body(self, now: float | None = None) -> dict:
        """The status message (docs/protocol.md#status)."""
        now = time.monotonic() if now is None else now
        health = self._health()
        with self._skew_lock:
            skew = dict(self._skew)
        return {
            "robot": self.robot, "t": float(self._last_t or 0.0), "running": bool(self.running),
            "estop": bool(self.estopped), "overruns": self.overruns, "loops": self._loops,
            "drops": self.drops.snapshot(), "wall_t": time.time(), "faults": list(self._faults)[:32],
            "moving_allowed": bool(self._moving_allowed), "battery": self._battery(health),
            "drivers": self._driver_states(health), "pose_source": self._pose_source(health),
            "last_heartbeat_age_s": self.heartbeat.age(now),
            "last_wind_age_s": None if self._last_wind_rx is None else now - self._last_wind_rx,
            "clock_skew": skew,
        }

    def _health(self) -> dict:
        """driver.health() when the driver has one (HardwareDriver), else {}; never raises."""
        fn = getattr(self.driver, "health", None)
        if not callable(fn):
            return {}
        try:
            h = fn()
        except Exception:
            return {}
        return h if isinstance(h, dict) else {}

    def _battery(self, health: dict) -> dict | None:
        b = health.get("battery") if "battery" in health else {k: self._last_extra[k] for k in _BATTERY_FIELDS
                                                               if k in self._last_extra}
        if not isinstance(b, dict) or not b:
            return None
        out = {}
        for k, v in list(b.items())[:15]:
            if isinstance(v, bool) or not isinstance(v, (int, float, str)) or (isinstance(v, float) and not math.isfinite(v)):
                continue
            out[str(k)[:32]] = v if not isinstance(v, str) else v[:64]
        cap, charge = out.get("capacity_mah"), out.get("charge_mah")
        if "percent" not in out and isinstance(cap, (int, float)) and isinstance(charge, (int, float)) and cap > 0:
            out["percent"] = round(100.0 * charge / cap, 1)
        return out

    def _driver_states(self, health: dict) -> dict[str, str]:
        """Device -> state: from driver.health() when it reports devices (with the reason a device
        is missing), else read off the faults named "<state>:<device>" and a failed open()."""
        out: dict[str, str] = {}
        devices = health.get("devices")
        errors = health.get("errors") if isinstance(health.get("errors"), dict) else {}
        if isinstance(devices, dict) and devices:
            for name, st in list(devices.items())[:16]:
                if isinstance(st, dict):
                    st = st.get("state", st.get("status", "?"))
                why = errors.get(name)
                out[str(name)[:64]] = (f"{st}: {why}" if why else str(st))[:128]
            return out
        for f in self._faults:
            state, sep, dev = f.partition(":")
            if sep and dev and state in ("serial", "stale", "missing"):
                out[dev[:64]] = state
        if self._open_fault is not None:
            cause, detail = self._open_fault
            dev = cause.partition(":")[2] or "driver"
            out[dev[:64]] = f"open failed: {detail}"[:128]
        return out

    def _pose_source(self, health: dict) -> str:
        if isinstance(health.get("pose_source"), str):
            return health["pose_source"][:64]
        if self.driver is not None and self.driver.lockstep:
            return "sim"
        label = getattr(getattr(self.driver, "pose", None), "label", None)
        return label[:64] if isinstance(label, str) else ""

    @staticmethod
    def _notify(state: str) -> None:
        notify(state)  # no-op without $NOTIFY_SOCKET; never raises

    # ------------------------------------------------------------------ control messages
    def _apply_control(self) -> None:
        applied = False
        while True:
            try:
                msg = self._control_q.get_nowait()
            except queue.Empty:
                if applied:
                    self._publish_status(force=True)
                return
            applied = True
            cmd, trial = msg["cmd"], msg.get("trial") or ""
            ok, detail = True, ""
            if cmd == "estop":
                self.event("estop", trial)
                continue  # acknowledged from the Zenoh callback already
            elif cmd == "start":
                self.estopped = False
                self.running = True
                self.event("start", trial)
                held = self.hold_reasons()
                detail = f"not moving yet: {', '.join(held)}" if held else ""
            elif cmd == "stop":
                self.running = False
                self.driver.stop()
                self.event("stop", trial)
            elif cmd == "reset" and trial and trial == self._reset_trial:
                self.event("reset", trial)  # a repeated reset (the launcher re-sends until every robot answers)
            elif cmd in ("params", "reset"):
                if msg["params"]:
                    ok, detail = self._set_params(msg["params"], trial)
                if cmd == "reset":
                    self._reset_trial = trial
                    self.controller.reset()
                    self.peers.clear()
                    flush = getattr(self.driver, "flush", None)
                    if flush and self.driver_open:
                        flush()
                    self._detecting = self._holding = self._had_peers = False
                    self._last_t = None
                    self.delivery = {"heard": 0, "near": 0, "ticks": 0}
                    with self._census_cond:
                        self._census.clear()
                    self.event("reset", trial)
            if msg.get("id") is not None:
                self._send_ack(self.ledger.finish(msg["id"], self._ack_body(msg["id"], cmd, ok, detail)))

    def hold_reasons(self) -> list[str]:
        """Why the robot would not move now even if running: faults, e-stop, holding, no driver."""
        out = list(self._faults)
        if self.estopped:
            out.append("estop")
        if self._holding:
            out.append("holding (every peer lost)")
        if not self.driver_open and not self._faults:
            out.append("driver not open")
        return out

    def _set_params(self, changes: dict, trial: str = "") -> tuple[bool, str]:
        new = {**self._control_dict, **changes}
        try:
            params = ControlParams.from_dict(new, origin="control")
            params.check_law(self.law)
        except ConfigError as exc:
            self.event("fault", f"bad_params[{trial}]: {exc}" if trial else f"bad_params: {exc}")
            self.drops.add("control:bad_params")
            return False, f"bad_params: {exc}"
        self._control_dict, self.params = new, params
        self.controller = Controller(params, self.law)
        self.event("params", json.dumps(changes, sort_keys=True))
        return True, ""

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
        faults = tuple(dict.fromkeys(faults))
        if faults == self._faults:
            return
        new = sorted(set(faults) - set(self._faults))
        cleared = sorted(set(self._faults) - set(faults))
        self._faults = faults
        if faults:
            self._moving_allowed = False
        for f in new:
            self.event("fault", f)
        for f in cleared:
            self.event("fault_cleared", f)
        if new or cleared:
            self._publish_status(force=True)
            # `systemctl status swarmd` shows what holds the robot (a no-op without systemd)
            self._notify(f"STATUS={'faults: ' + ', '.join(faults) if faults else 'running'}"[:400])

    def _agent_faults(self, now: float) -> tuple[str, ...]:
        """Faults the agent itself decides (not the driver): the dead-man heartbeat."""
        if self.heartbeat_timeout_s and not self.heartbeat.alive(now):
            return (FAULT_HEARTBEAT_LOST,)
        return ()

    def _degraded_step(self) -> None:
        """The driver is not open: keep the wheels stopped, stay visible, retry it."""
        now = time.monotonic()
        self._last_loop, self._stalled = now, False
        self._moving_allowed = False
        if now >= self._next_open and self._open_driver():
            return
        self._set_faults((self._open_fault[0],) + self._agent_faults(now))
        self._publish_status()
        if self.settings.watchdog:
            self._watchdog_feeder.tick()  # the process is healthy; the device is not
        self.stopping.wait(min(1.0 / self.settings.rate_hz, max(0.0, self._next_open - now)))

    def step(self, timeout: float) -> Observation | None:
        """One loop iteration. Returns the observation handled, or None (no observation)."""
        self._apply_control()
        if not self.driver_open:
            self._degraded_step()
            return None
        d = self.driver
        try:
            obs = d.observe(timeout)
        except TimeoutError as exc:
            if not d.lockstep:  # in lockstep the world is paused, not broken
                d.stop()
                self._set_faults(("stale:observe",) + self._agent_faults(time.monotonic()))
                log.debug("%s", exc)
            self._publish_status()  # once a second even while no observation comes
            return None
        except DriverFault as exc:
            d.stop()
            self._set_faults((exc.cause,) + self._agent_faults(time.monotonic()))
            return None
        if d.lockstep and obs.extra.get("prime"):
            self._prime(obs)
            return obs
        now = time.monotonic()
        period = 1.0 / self.settings.rate_hz
        if not d.lockstep and now - self._last_loop > self.settings.overrun_factor * period and self._loops:
            self.overruns += 1
        self._last_loop = now
        self._stalled = False
        self._loops += 1
        self._last_extra = obs.extra
        agent_faults = self._agent_faults(now)
        self._set_faults(tuple(obs.faults) + ((self._act_fault,) if self._act_fault else ()) + agent_faults)
        if FAULT_NO_POSE_FIX not in obs.faults:  # a robot that does not know where it is says nothing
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
        self._moving_allowed = not self._faults and self.running and not self.estopped and not self._holding
        if self._faults:
            d.stop()
        elif self._moving_allowed:
            cmd, _diag = self.controller.step(obs, nb, dt)
        self._count_delivery(n_peers, len(ids))
        self._rescope(obs.pose, delta_d)  # before acting: in lockstep the server hears our subscriptions first
        try:
            with self._act_lock:
                d.act(STOP if self.estopped else cmd)
            if self._act_fault:
                self._act_fault = None  # a command went through again: cleared at the next observation
        except DriverFault as exc:  # e.g. the serial port went away mid-write
            d.stop()
            self._act_fault = exc.cause
            self._set_faults(tuple(obs.faults) + (exc.cause,) + agent_faults)
            return obs
        if not d.lockstep or obs.tick % max(1, int(self.settings.rate_hz)) == 0:
            self._publish_status()
        if self.settings.watchdog and not d.lockstep:
            self._watchdog_feeder.tick()  # only after a full, healthy iteration
        return obs

    def _lockstep_barrier(self, obs: Observation) -> None:
        """Wait for this tick's states.

        Scoped (the default): the sim server's census of the tick says how many states were
        published in each cell; wait for all of them in the cells subscribed before this tick
        (those the router surely knew of when the peers published). Unscoped: wait for exactly
        the run's members the world holds (the roster the sim server sends), or, without a roster,
        for swarm_size - 1 peers."""
        members = obs.extra.get("members") if isinstance(obs.extra, dict) else None
        if members is not None and self.peers.members != frozenset(members):
            self.peers.set_members(members)
        wait = self.settings.lockstep_peer_wait_s
        if self.scoped:
            deadline = time.monotonic() + wait
            census = self._wait_census(obs.tick, wait)
            if census is None:
                self.drops.add("census:missing")
                return
            expected = {c: n for c, n in census.items() if c in self.scope.cells}
            if self._state_cell in expected:
                expected[self._state_cell] -= 1  # my own state is counted there
            self.peers.wait_cells(obs.tick, expected, max(0.0, deadline - time.monotonic()))
        elif members is not None:
            self.peers.wait_tick(obs.tick, members, wait)
        else:
            self.peers.wait_tick(obs.tick, max(0, int(obs.swarm_size or 0) - 1), wait)

    def _wait_census(self, tick: int, timeout_s: float) -> dict | None:
        deadline = time.monotonic() + timeout_s
        with self._census_cond:
            while tick not in self._census:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._census_cond.wait(left)
            return self._census[tick]

    def _rescope(self, pose, delta_d: float) -> None:
        """Subscribe to every cell within Delta_d + margin of where the robot is (swarmd/scope.py),
        forget the cells left behind (with hysteresis)."""
        if not self.scoped or self.session is None:
            return
        add, drop = self.scope.update(float(pose[0]), float(pose[1]), float(delta_d) + MARGIN_M)
        for c in drop:
            sub = self._cell_subs.pop(c, None)
            if sub is not None:
                try:
                    sub.undeclare()
                except Exception:
                    pass
        for c in sorted(add):
            self._cell_subs[c] = self.session.declare_subscriber(keys.state_cell(self.swarm, c), self._on_state)

    def _prime(self, obs: Observation) -> None:
        """A priming observation (lockstep, before a trial's first tick): subscribe around where the
        robot stands, then answer, so that the first tick's states all reach their neighbours."""
        members = obs.extra.get("members")
        if members is not None and self.peers.members != frozenset(members):
            self.peers.set_members(members)
        speed = float(np.hypot(*obs.wind)) if np.all(np.isfinite(obs.wind)) else 0.0
        self._rescope(obs.pose, self.controller.delta_d_m(speed))
        answer = getattr(self.driver, "answer_prime", None)
        if answer is not None:
            answer()

    def _count_delivery(self, heard: int, near: int) -> None:
        """States received this period (from peers) and how many were neighbours within Delta_d:
        summed for the trial, and told to a lockstep driver (the sim server averages them)."""
        self.delivery["heard"] += int(heard)
        self.delivery["near"] += int(near)
        self.delivery["ticks"] += 1
        report = getattr(self.driver, "report_delivery", None)
        if report is not None:
            report(int(heard), int(near))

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
