"""Hardware mode: the same campaign with real robots, driven over Zenoh.

For the whole campaign the supervisor publishes the dead-man heartbeat (swarmd.heartbeat) and,
unless `[hardware.wind] source = "none"`, the wind (each trial's configured wind, or an anemometer
on this machine). Per trial: it waits for every robot's liveliness token; draws each robot's
release pose from the trial's seed in the release region and asks the operator to place the robots
there (a prompt listing the poses); sends each robot its pose fix, so that odometry restarts from
it, and waits for every acknowledgement; sends `stop`, `params` (formation, D1) and `start`, each
acknowledged by every robot; records every event from swarm/<s>/robots/*/event (each committed to
SQLite within one poll period of its arrival) and every state (the trajectory), decides
"established" from the states it receives (swarmd.control.formations, the one rule), and sends `stop` when
the trial is decided or over. Success is the trial's rule (swarmd.rules, the one implementation) on
the window after the formation was established: the robots' states are the samples (each carries
the sensor's detection flag), and for "any-robot" a detection event counts as well, in case a state
is lost. An e-stop (any robot's `estop` event, or one seen on
the control key) ends the trial at once; it is recorded as a failure with `estopped` in its
outcome, and the next trial's prompt says the swarm is e-stopped.
A supervisor crash loses nothing that was received: events are already in the database, and the
trial, not being done, is run again on resume.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from typing import Callable

import numpy as np

from swarmd import keys
from swarmd.errors import ConfigError, StopCampaign
from swarmd.heartbeat import HeartbeatSender, default_source
from swarmd.messages import DropCounter, pack, receive
from swarmd.station import Commander, FixedWindSource, Outcome, WindSender
from swarmd.control.formations import EstablishLimits, EstablishmentDetector
from swarmd.rules import DetectionWindow, check_rule, decide_any
from swarmd.science.coverage import DEFAULT_S_TH
from swarmd.supervisor.records import CampaignStore, TrialResult, TrialRow
from swarmd.supervisor.spec import CampaignSpec

_PLACEMENT_STREAM = 0x706C6163  # "plac": the release poses' own random stream of the trial seed


def console_operator(prompt: str) -> str:
    """Ask the person at the terminal; EOF (no terminal) means stop."""
    try:
        return input(prompt)
    except EOFError:
        return "q"


def release_poses(region, robot_ids, seed: int, min_separation_m: float = 0.4,
                  attempts: int = 2000) -> dict[str, tuple[float, float, float]]:
    """Each robot's release pose: uniform in region (xmin, xmax, ymin, ymax), at least
    min_separation_m apart, heading uniform; drawn from the trial's seed, so a trial always
    places its robots the same way."""
    xmin, xmax, ymin, ymax = (float(v) for v in region)
    rng = np.random.default_rng([int(seed), _PLACEMENT_STREAM])
    placed: dict[str, tuple[float, float, float]] = {}
    for rid in sorted(robot_ids):
        for _ in range(attempts):
            x, y = float(rng.uniform(xmin, xmax)), float(rng.uniform(ymin, ymax))
            if all(math.hypot(x - px, y - py) >= min_separation_m for px, py, _ in placed.values()):
                placed[rid] = (x, y, float(rng.uniform(-math.pi, math.pi)))
                break
        else:
            raise ConfigError("swarm.release_region", [xmin, xmax, ymin, ymax],
                              f"cannot place {len(robot_ids)} robots {min_separation_m:g} m apart")
    return placed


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
        self._robots: list[str] = list(self.hw.robot_ids)
        self.placement: dict[str, tuple[float, float, float]] = {}  # the current trial's release poses
        self._control = session.declare_publisher(keys.control(sid))
        self._subs = [
            session.declare_subscriber(keys.event_all(sid), self._on_event),
            session.declare_subscriber(keys.state_all(sid), self._on_state),
            session.liveliness().declare_subscriber(keys.liveliness_all(sid), self._on_token, history=True),
        ]
        self.commander = Commander(session, sid, source=default_source("supervisor"))
        self.heartbeat = HeartbeatSender(session, sid, source=default_source("supervisor"),
                                         period_s=self.hw.heartbeat_period_s).start()
        self._wind_now: FixedWindSource | None = None
        self.wind = self._start_wind()

    def _start_wind(self) -> WindSender | None:
        w = self.hw.wind
        if w.source == "none":
            return None
        if w.source == "serial":
            from drivers.wind import SerialAnemometer

            anemometer = SerialAnemometer(w.port, w.baud, stale_after_s=2.0)
            anemometer.open()
            self._anemometer = anemometer

            def source():
                faults = anemometer.faults()
                return (None, faults[0]) if faults else (anemometer.latest((0.0, 0.0, w.heading_rad), (0.0, 0.0)), None)
        else:
            def source():
                fixed = self._wind_now
                return (None, "no trial yet") if fixed is None else fixed()
        return WindSender(self.session, self.hw.swarm_id, source, rate_hz=w.rate_hz, name="supervisor",
                          on_gap=lambda why: why and self.log(f"  wind: no reading ({why})")).start()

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
            if msg["kind"] == "estop" and trial["estopped"] is None:
                trial["estopped"] = f"{msg['robot']} reported an e-stop"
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
            trial["poses"][msg["robot"]] = (x, y, th)
            index = trial["index"].setdefault(msg["robot"], len(trial["index"]))
            if index < trial["window"].n:
                trial["window"].add_one(index, rel, bool(msg["detection"]))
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

    def _command(self, cmd: str, trial: TrialRow | None = None, params: dict | None = None) -> Outcome:
        """An acknowledged command to every robot of the trial (RuntimeError naming the silent
        ones; ConfigError when a robot refuses the campaign's parameters)."""
        trial_id = None if trial is None else f"{trial.campaign_id}/{trial.id}"
        out = self.commander.control(cmd, sorted(self._robots), params=params, trial=trial_id,
                                     timeout_s=self.hw.ack_timeout_s)
        if out.refused:
            detail = "; ".join(f"{r}: {out.acks[r]['detail']}" for r in out.refused)
            raise ConfigError(f"swarm ({cmd})", params, f"refused by the robots: {detail}")
        if out.missing:
            raise RuntimeError(f"{cmd} not acknowledged within {self.hw.ack_timeout_s:g} s by {', '.join(out.missing)}")
        return out

    def _wait_for_robots(self, n: int) -> list[str]:
        """The robots of the trial: hardware.robot_ids, or the first n live ones by id."""
        deadline = time.monotonic() + self.hw.join_timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                alive = {r for r in self._alive if self._expected(r)}
            if len(alive) >= n:
                return sorted(self.hw.robot_ids) if self.hw.robot_ids else sorted(alive)[:n]
            time.sleep(self.poll_s)
        raise RuntimeError(f"only {len(alive)} of {n} robots alive after {self.hw.join_timeout_s:g} s: {sorted(alive)}")

    def _place(self, trial: TrialRow, attempt: int, robots: list[str]) -> None:
        """The operator prompt (with each robot's release pose), then the pose fixes."""
        p = trial.params
        region = p["release_region"]
        head = (f"\n[trial {trial.id} attempt {attempt}] {trial.config_key} repetition {trial.repetition}\n")
        if self.heartbeat.estop:
            head += f"  the swarm is E-STOPPED ({self.heartbeat.estop}); Enter releases it for this trial.\n"
        wind = f"wind {trial.wind_mps:g} m/s towards {self.spec.wind.direction_rad:g} rad"
        if not self.hw.place_robots:
            self.placement = {}
            self._ask(head + f"  place the {trial.robots} robots at random in x [{region[0]:g}, {region[1]:g}] m, "
                             f"y [{region[2]:g}, {region[3]:g}] m; {wind}.\n  Enter = start, q = stop the campaign: ")
            return
        self.placement = release_poses(region, robots, trial.seed, self.hw.min_separation_m)
        lines = "".join(f"    {r}: x {x:.2f} m, y {y:.2f} m, heading {th:+.2f} rad\n"
                        for r, (x, y, th) in self.placement.items())
        self._ask(head + f"  place the {trial.robots} robots ({wind}):\n{lines}"
                         f"  Enter = placed (pose fixes are sent, then the trial starts), q = stop the campaign: ")
        out = self.commander.pose_fixes(self.placement, timeout_s=self.hw.ack_timeout_s)
        bad = out.missing + out.refused
        if bad:
            raise RuntimeError("pose fixes not applied by " + ", ".join(
                f"{r} ({out.acks[r]['detail'] if out.acks.get(r) else 'no acknowledgement'})" for r in bad))
        self.log(f"  pose fixes acknowledged by {', '.join(out.targets)}")

    def _ask(self, prompt: str) -> str:
        answer = (self.operator(prompt) or "").strip().lower()
        if answer in ("q", "quit", "stop"):
            raise StopCampaign("operator stopped the campaign")
        return answer

    def run(self, trial: TrialRow, attempt: int) -> TrialResult:
        p = trial.params
        wind = p["world"]["wind"]
        direction = float(wind.get("direction_rad", 0.0))
        self._wind_now = FixedWindSource(float(trial.wind_mps), direction)  # for wind.source = "trial"
        self._robots = self._wait_for_robots(trial.robots)
        self._place(trial, attempt, self._robots)
        est = p["established"]
        detector = EstablishmentDetector(trial.formation, trial.d1_m, (np.cos(direction), np.sin(direction)),
                                         EstablishLimits.from_mapping(est))
        rule = check_rule(p.get("rule", "any-robot"), "trial.success")
        s_th = float(p.get("s_th", DEFAULT_S_TH))
        window = DetectionWindow(trial.robots, p["time_limit_s"])
        ids = list(self.hw.robot_ids) if self.hw.robot_ids else []
        drops_before = self.drops.total
        self._command("stop")
        self._command("params", trial, {"formation": trial.formation, "d1_m": p["d1_m"]})
        t0 = time.time()
        with self._lock:
            self._trial = {"id": trial.id, "attempt": attempt, "t0": t0, "events": [], "trajectory": [],
                           "poses": {}, "wind": None, "first_detection": None, "unsaved": [],
                           "detections": [], "estopped": None, "window": window,
                           "index": {r: k for k, r in enumerate(ids)}}
        t_form = None
        try:
            self._command("start", trial)
            self.log(f"  started; waiting for the formation (at most {p['max_formation_s']:g} s)")
            while True:
                time.sleep(self.poll_s)
                now = time.time() - t0
                with self._lock:
                    rec = self._trial
                    poses = dict(rec["poses"])
                    detections = list(rec["detections"])
                    unsaved, rec["unsaved"] = rec["unsaved"], []
                    if rec["estopped"] is None and self.heartbeat.estop:
                        rec["estopped"] = f"e-stop {self.heartbeat.estop} on the control key"
                    estopped = rec["estopped"]
                self._save_events(trial.id, attempt, unsaved)
                if estopped:
                    self.log(f"  E-STOP: {estopped}; the trial ends here")
                    break
                if t_form is None and len(poses) >= trial.robots:
                    t_form = detector.update(now, np.array(list(poses.values())))
                    if t_form is not None:
                        with self._lock:
                            window.open(t_form)
                        self.log(f"  formation established at {t_form:.1f} s")
                if t_form is None and now > p["max_formation_s"]:
                    break
                # only "any-robot" can be decided before the window ends
                if t_form is not None and (now > t_form + p["time_limit_s"]
                                           or (rule == "any-robot" and decide_any(t_form, detections, p["time_limit_s"]))):
                    break
        finally:
            self._stop_trial(trial)
            with self._lock:
                rec, self._trial = self._trial, None
            self._save_events(trial.id, attempt, rec["unsaved"])
        wall = time.time() - t0
        first = rec["first_detection"]
        first_s, robot = (first if first is not None else (None, None))
        with self._lock:
            verdicts = window.decisions(s_th)
            summary = window.summary(s_th)
        verdicts["any-robot"] = verdicts["any-robot"] or decide_any(t_form, rec["detections"], p["time_limit_s"])
        if rec["estopped"]:
            verdicts = {r: False for r in verdicts}
        summary["rules"] = verdicts
        decided = verdicts[rule]
        success = decided
        if self.hw.confirm_results:
            answer = self._ask(f"  result: {'SUCCESS' if success else 'failure'}. Enter = keep, f = flip: ")
            if answer == "f":
                success = not success
        final = np.array([pose[:2] for pose in rec["poses"].values()]) if rec["poses"] else None
        fe = None
        if final is not None and len(final):
            from swarmd.control.metrics import formation_error

            fe = formation_error(final, (np.cos(direction), np.sin(direction)), trial.d1_m)
        faults = [f"{e['robot']}: " + (e["detail"] if e["kind"] == "fault" else f"{e['kind']} {e['detail'] or ''}".strip())
                  for e in rec["events"] if e["kind"] in ("fault", "estop", "token_lost")]
        # events were committed one by one as they came: do not store them twice
        return TrialResult(
            success=success, established=t_form is not None, time_to_formation_s=t_form,
            first_detection_s=first_s, detecting_robot=robot, formation_error=fe, collisions=0,
            dropped_messages=self.drops.total - drops_before, faults=faults, sim_seconds=None, wall_seconds=wall,
            outcome={"mode": "hardware", "events": len(rec["events"]), "drops": self.drops.snapshot(),
                     "operator_flipped": success != decided, "estopped": rec["estopped"],
                     "rule": rule, "rules": verdicts, "window": summary,
                     "placement": {r: list(v) for r, v in self.placement.items()}},
            trajectory=rec["trajectory"][:: int(p.get("trajectory_stride", 1))] if p.get("record_trajectory", True) else [],
        )

    def _save_events(self, trial_id: int, attempt: int, events: list[dict]) -> None:
        """Commit events on the supervisor's thread (SQLite connections stay single-threaded),
        within one poll period of their arrival."""
        for ev in events:
            self.store.add_event(trial_id, attempt, ev)

    def _stop_trial(self, trial: TrialRow) -> None:
        """`stop` to every robot, acknowledged if they can (a cut-off robot cannot: it has
        stopped itself for want of the heartbeat, and is named in the log)."""
        try:
            out = self.commander.control("stop", sorted(self._robots), trial=f"{trial.campaign_id}/{trial.id}",
                                         timeout_s=self.hw.ack_timeout_s)
            if out.missing:
                self.log(f"  stop not acknowledged by {', '.join(out.missing)}")
        except Exception as exc:
            self.log(f"  stop failed: {exc}")
            self._send("stop", trial)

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
        for part in (self.wind, self.heartbeat):
            if part is not None:
                part.stop()
        if getattr(self, "_anemometer", None) is not None:
            self._anemometer.close()
        self.commander.close()
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        if self._own_session:
            self.session.close()
