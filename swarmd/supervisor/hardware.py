"""Hardware mode: the same campaign with real robots, driven over Zenoh.

Per trial: the operator places the robots and confirms (a prompt on the terminal); the supervisor
waits for every robot's liveliness token, sends `params` (formation, D1) then `start` on the swarm
control key, records every event from swarm/<s>/robots/*/event (each committed to SQLite within one
poll period of its arrival) and every state (the trajectory), decides "established" from the states it receives
(swarmd.control.formations, the one rule), and sends `stop` when the trial is decided or over. Success is
decided by detection events (a state with detection=true counts as well, in case an event is lost).
A supervisor crash loses nothing that was received: events are already in the database, and the
trial, not being done, is run again on resume.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Callable

import numpy as np

from swarmd import keys
from swarmd.errors import ConfigError, StopCampaign
from swarmd.messages import DropCounter, pack, receive
from swarmd.control.formations import EstablishLimits, EstablishmentDetector, decide_success
from swarmd.supervisor.records import CampaignStore, TrialResult, TrialRow
from swarmd.supervisor.spec import CampaignSpec


def console_operator(prompt: str) -> str:
    """Ask the person at the terminal; EOF (no terminal) means stop."""
    try:
        return input(prompt)
    except EOFError:
        return "q"


class HardwareRunner:
    def __init__(self, spec: CampaignSpec, store: CampaignStore, operator: Callable[[str], str] = console_operator,
                 session=None, poll_s: float = 0.05, log: Callable[[str], None] | None = None):
        if spec.hardware is None:
            raise ConfigError("hardware", None, "hardware mode needs a [hardware] table")
        self.spec = spec
        self.hw = spec.hardware
        self.store = store
        self.operator = operator
        self.poll_s = poll_s
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self._own_session = session is None
        if session is None:
            from swarmd.bus import open_session

            session = open_session(self.hw.zenoh)
        self.session = session
        sid = self.hw.swarm_id
        self.drops = DropCounter()
        self._lock = threading.Lock()
        self._alive: set[str] = set()
        self._trial: dict | None = None  # the trial being recorded, touched by Zenoh callbacks
        self._control = session.declare_publisher(keys.control(sid))
        self._subs = [
            session.declare_subscriber(keys.event_all(sid), self._on_event),
            session.declare_subscriber(keys.state_all(sid), self._on_state),
            session.liveliness().declare_subscriber(keys.liveliness_all(sid), self._on_token, history=True),
        ]

    # ------------------------------------------------------------ zenoh callbacks
    def _on_token(self, sample) -> None:
        robot = keys.robot_of(str(sample.key_expr))
        if robot is None or str(sample.key_expr).count("/") != 3:
            return
        import zenoh

        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(robot)
            else:
                self._alive.discard(robot)
                if self._trial is not None:
                    ev = {"robot": robot, "t": None, "kind": "token_lost", "detail": "liveliness token gone",
                          "received_at": time.time()}
                    self._trial["events"].append(ev)
                    self._trial["unsaved"].append(ev)

    def _on_event(self, sample) -> None:
        msg = receive("event", sample.payload.to_bytes(), self.drops)
        if msg is None:
            return
        now = time.time()
        with self._lock:
            trial = self._trial
            if trial is None or not self._expected(msg["robot"]):
                return
            ev = dict(msg, received_at=now)
            trial["events"].append(ev)
            trial["unsaved"].append(ev)
            if msg["kind"] == "detection":
                trial["detections"].append(now - trial["t0"])
                if trial["first_detection"] is None:
                    trial["first_detection"] = (now - trial["t0"], msg["robot"])

    def _on_state(self, sample) -> None:
        msg = receive("state", sample.payload.to_bytes(), self.drops)
        if msg is None:
            return
        now = time.time()
        with self._lock:
            trial = self._trial
            if trial is None or not self._expected(msg["robot"]):
                return
            rel = now - trial["t0"]
            x, y, th = msg["pose"]
            trial["poses"][msg["robot"]] = (x, y)
            trial["wind"] = msg["wind"]
            trial["trajectory"].append((msg["seq"], rel, msg["robot"], x, y, th, None, None, msg["gas"],
                                        msg["detection"]))
            if msg["detection"]:
                trial["detections"].append(rel)
                if trial["first_detection"] is None:
                    trial["first_detection"] = (rel, msg["robot"])

    def _expected(self, robot: str) -> bool:
        return not self.hw.robot_ids or robot in self.hw.robot_ids

    # ------------------------------------------------------------ one trial
    def _send(self, cmd: str, trial: TrialRow | None = None, params: dict | None = None) -> None:
        body = {"cmd": cmd, "t": time.time(), "params": params or {}}
        if trial is not None:
            body["trial"] = f"{trial.campaign_id}/{trial.id}"
        self._control.put(pack("control", body))

    def _wait_for_robots(self, n: int) -> None:
        deadline = time.monotonic() + self.hw.join_timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                alive = {r for r in self._alive if self._expected(r)}
            if len(alive) >= n:
                return
            time.sleep(self.poll_s)
        raise RuntimeError(f"only {len(alive)} of {n} robots alive after {self.hw.join_timeout_s:g} s: {sorted(alive)}")

    def _ask(self, prompt: str) -> str:
        answer = (self.operator(prompt) or "").strip().lower()
        if answer in ("q", "quit", "stop"):
            raise StopCampaign("operator stopped the campaign")
        return answer

    def run(self, trial: TrialRow, attempt: int) -> TrialResult:
        p = trial.params
        region = p["release_region"]
        self._ask(
            f"\n[trial {trial.id} attempt {attempt}] {trial.config_key} repetition {trial.repetition}\n"
            f"  place the {trial.robots} robots at random in x [{region[0]:g}, {region[1]:g}] m, "
            f"y [{region[2]:g}, {region[3]:g}] m; wind {trial.wind_mps:g} m/s.\n"
            f"  Enter = start, q = stop the campaign: "
        )
        self._wait_for_robots(trial.robots)
        est = p["established"]
        wind = p["world"]["wind"]
        direction = float(wind.get("direction_rad", 0.0))
        detector = EstablishmentDetector(trial.formation, trial.d1_m, (np.cos(direction), np.sin(direction)),
                                         EstablishLimits.from_mapping(est))
        drops_before = self.drops.total
        self._send("stop")
        self._send("params", trial, {"formation": trial.formation, "d1_m": p["d1_m"]})
        t0 = time.time()
        with self._lock:
            self._trial = {"id": trial.id, "attempt": attempt, "t0": t0, "events": [], "trajectory": [],
                           "poses": {}, "wind": None, "first_detection": None, "unsaved": [],
                           "detections": []}
        self._send("start", trial)
        self.log(f"  started; waiting for the formation (at most {p['max_formation_s']:g} s)")
        t_form = None
        try:
            while True:
                time.sleep(self.poll_s)
                now = time.time() - t0
                with self._lock:
                    rec = self._trial
                    poses = dict(rec["poses"])
                    detections = list(rec["detections"])
                    unsaved, rec["unsaved"] = rec["unsaved"], []
                self._save_events(trial.id, attempt, unsaved)
                if t_form is None and len(poses) >= trial.robots:
                    t_form = detector.update(now, np.array(list(poses.values())))
                    if t_form is not None:
                        self.log(f"  formation established at {t_form:.1f} s")
                if t_form is None and now > p["max_formation_s"]:
                    break
                if t_form is not None and (now > t_form + p["time_limit_s"]
                                           or decide_success(t_form, detections, p["time_limit_s"])):
                    break
        finally:
            self._send("stop", trial)
            with self._lock:
                rec, self._trial = self._trial, None
            self._save_events(trial.id, attempt, rec["unsaved"])
        wall = time.time() - t0
        first = rec["first_detection"]
        first_s, robot = (first if first is not None else (None, None))
        decided = decide_success(t_form, rec["detections"], p["time_limit_s"])
        success = decided
        if self.hw.confirm_results:
            answer = self._ask(f"  result: {'SUCCESS' if success else 'failure'}. Enter = keep, f = flip: ")
            if answer == "f":
                success = not success
        final = np.array(list(rec["poses"].values())) if rec["poses"] else None
        fe = None
        if final is not None and len(final):
            from swarmd.control.metrics import formation_error

            fe = formation_error(final, (np.cos(direction), np.sin(direction)), trial.d1_m)
        faults = [f"{e['robot']}: {e['detail']}" for e in rec["events"] if e["kind"] in ("fault", "estop", "token_lost")]
        # events were committed one by one as they came: do not store them twice
        return TrialResult(
            success=success, established=t_form is not None, time_to_formation_s=t_form,
            first_detection_s=first_s, detecting_robot=robot, formation_error=fe, collisions=0,
            dropped_messages=self.drops.total - drops_before, faults=faults, sim_seconds=None, wall_seconds=wall,
            outcome={"mode": "hardware", "events": len(rec["events"]), "drops": self.drops.snapshot(),
                     "operator_flipped": success != decided},
            trajectory=rec["trajectory"][:: int(p.get("trajectory_stride", 1))] if p.get("record_trajectory", True) else [],
        )

    def _save_events(self, trial_id: int, attempt: int, events: list[dict]) -> None:
        """Commit events on the supervisor's thread (SQLite connections stay single-threaded),
        within one poll period of their arrival."""
        for ev in events:
            self.store.add_event(trial_id, attempt, ev)

    def recover(self) -> None:
        try:
            self._send("stop")
        except Exception:
            pass

    def close(self) -> None:
        try:
            self._send("stop")
        except Exception:
            pass
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        if self._own_session:
            self.session.close()
