"""Swarm recordings in MCAP with Foxglove's well-known schemas (foxglove-sdk), and the same
channels served live to Foxglove (`swarm watch --foxglove`).

Topics (one set per robot R, created when R is first seen):

| topic | schema | what |
|---|---|---|
| `/robots/R/pose` | foxglove.PoseInFrame (frame `world`) | the pose the robot reports |
| `/tf` | foxglove.FrameTransforms | `world` -> `R` for every robot logged at that instant |
| `/robots/R/scan` | foxglove.LaserScan (frame `R`) | laser scan (sim observations; hardware scans are not on Zenoh) |
| `/robots/R/gas` | swarmd.GasReading (JSON) | `t` (the robot's clock), `gas`, `detection` |
| `/robots/R/wind` | swarmd.WindReading (JSON) | `t` (the robot's clock), `u`, `v`, `speed_mps`, `direction_rad` (world frame, where the air goes) |
| `/robots/R/status` | swarmd.Status (JSON) | the agent's status message as received |
| `/scene` | foxglove.SceneUpdate | per robot: a wind arrow, a sphere (red while detecting) and its id |
| `/events` | foxglove.Log | every agent event: `name` = robot, `message` = "kind: detail" |
| `/swarm/wind` | swarmd.WindReading (JSON) | the broadcast wind (swarm/<s>/wind) |

Every message's log time and timestamp are the same instant, in ns: ``(epoch_s + t) * 1e9``
where ``t`` is the time the caller gives (sim time for a simulated run, so the recording's clock
is the sim's; `swarm record` passes wall-clock time of receipt with epoch_s = 0).

Example, a simulator logging every tick (the World's observations are what the robots receive)::

    from swarmd.cli.mcap_log import SwarmRecording

    with SwarmRecording("run.mcap", epoch_s=time.time()) as rec:
        def on_tick(world):
            rec.log_world(world, events=server.events)   # poses, scans, gas, wind, new events
        swarm.run_trial(setup, progress=on_tick)

or, message by message::

    rec.log_observation("r01", obs)                      # a swarmd.driver.Observation
    rec.log_event(12.5, "r01", "detection", "gas=0.41")

Thread-safe: Zenoh callbacks of several threads may log into one recording.
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path

import foxglove
from foxglove import channels as fch
from foxglove import messages as fm

from swarmd.errors import ConfigError

FRAME = "world"

_GAS_SCHEMA = {"type": "object", "title": "swarmd.GasReading", "properties": {
    "robot": {"type": "string"}, "t": {"type": "number", "description": "the robot's clock, s"},
    "gas": {"type": "number", "description": "gas reading (sensor units; g/m^3 in the sim)"},
    "detection": {"type": "boolean"}}}
_WIND_SCHEMA = {"type": "object", "title": "swarmd.WindReading", "properties": {
    "robot": {"type": "string"}, "t": {"type": "number"}, "u": {"type": "number"}, "v": {"type": "number"},
    "speed_mps": {"type": "number"}, "direction_rad": {"type": "number"}}}
_STATUS_SCHEMA = {"type": "object", "title": "swarmd.Status", "properties": {
    "robot": {"type": "string"}, "t": {"type": "number"}, "running": {"type": "boolean"},
    "estop": {"type": "boolean"}, "overruns": {"type": "integer"}, "loops": {"type": "integer"},
    "drops": {"type": "object"}}}

_LOG_LEVEL = {"fault": "Error", "estop": "Warning", "peer_lost": "Warning", "hold": "Warning",
              "overrun": "Warning", "detection": "Info"}


def _schema(name: str, doc: dict) -> foxglove.Schema:
    return foxglove.Schema(name=name, encoding="jsonschema", data=json.dumps(doc).encode())


def _ts(ns: int) -> fm.Timestamp:
    return fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _quat(theta: float) -> fm.Quaternion:
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def _pose(x: float, y: float, theta: float) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=x, y=y, z=0.0), orientation=_quat(theta))


class _Robot:
    """The channels of one robot (made on first use)."""

    def __init__(self, ctx, robot: str):
        base = f"/robots/{robot}"
        self.pose = fch.PoseInFrameChannel(f"{base}/pose", context=ctx)
        self.scan = fch.LaserScanChannel(f"{base}/scan", context=ctx)
        self.gas = foxglove.Channel(f"{base}/gas", schema=_schema("swarmd.GasReading", _GAS_SCHEMA),
                                    message_encoding="json", context=ctx)
        self.wind = foxglove.Channel(f"{base}/wind", schema=_schema("swarmd.WindReading", _WIND_SCHEMA),
                                     message_encoding="json", context=ctx)
        self.status = foxglove.Channel(f"{base}/status", schema=_schema("swarmd.Status", _STATUS_SCHEMA),
                                       message_encoding="json", context=ctx)


class SwarmLog:
    """Foxglove channels of one swarm in a foxglove Context (an MCAP file, a live server, or both)."""

    def __init__(self, context: "foxglove.Context | None" = None, *, epoch_s: float = 0.0, max_robots: int = 4096):
        self.ctx = context if context is not None else foxglove.Context()
        self.epoch_s = float(epoch_s)
        self.max_robots = max_robots
        self._lock = threading.Lock()
        self._robots: dict[str, _Robot] = {}
        self._tf = fch.FrameTransformsChannel("/tf", context=self.ctx)
        self._scene = fch.SceneUpdateChannel("/scene", context=self.ctx)
        self._events = fch.LogChannel("/events", context=self.ctx)
        self._swarm_wind = foxglove.Channel("/swarm/wind", schema=_schema("swarmd.WindReading", _WIND_SCHEMA),
                                            message_encoding="json", context=self.ctx)
        self._events_logged = 0
        self.refused = 0  # messages of robots beyond max_robots

    # ------------------------------------------------------------------ helpers
    def ns(self, t: float) -> int:
        return int(round((self.epoch_s + float(t)) * 1e9))

    def _robot(self, robot: str) -> _Robot | None:
        ch = self._robots.get(robot)
        if ch is None:
            if len(self._robots) >= self.max_robots:
                self.refused += 1
                return None
            ch = self._robots[robot] = _Robot(self.ctx, robot)
        return ch

    # ------------------------------------------------------------------ one robot's readings
    def log_pose(self, t: float, robot: str, pose) -> None:
        x, y, th = (float(v) for v in pose)
        ns = self.ns(t)
        with self._lock:
            ch = self._robot(robot)
            if ch is None:
                return
            ch.pose.log(fm.PoseInFrame(timestamp=_ts(ns), frame_id=FRAME, pose=_pose(x, y, th)), log_time=ns)
            self._tf.log(fm.FrameTransforms(transforms=[fm.FrameTransform(
                timestamp=_ts(ns), parent_frame_id=FRAME, child_frame_id=robot,
                translation=fm.Vector3(x=x, y=y, z=0.0), rotation=_quat(th))]), log_time=ns)

    def log_scan(self, t: float, robot: str, ranges, angle_min: float, angle_step: float) -> None:
        vals = [float(r) if math.isfinite(r) else float("inf") for r in ranges]
        if not vals:
            return
        ns = self.ns(t)
        msg = fm.LaserScan(timestamp=_ts(ns), frame_id=robot, pose=_pose(0.0, 0.0, 0.0),
                           start_angle=float(angle_min), end_angle=float(angle_min + angle_step * (len(vals) - 1)),
                           ranges=vals)
        with self._lock:
            ch = self._robot(robot)
            if ch is not None:
                ch.scan.log(msg, log_time=ns)

    def log_gas(self, t: float, robot: str, gas: float, detection: bool, clock: float | None = None) -> None:
        """`clock`: the reading's own time (the robot's clock, the JSON `t`); default `t`."""
        ns = self.ns(t)
        msg = {"robot": robot, "t": float(t if clock is None else clock), "gas": float(gas), "detection": bool(detection)}
        with self._lock:
            ch = self._robot(robot)
            if ch is not None:
                ch.gas.log(msg, log_time=ns)

    def log_wind(self, t: float, robot: str | None, wind, clock: float | None = None) -> None:
        """The wind a robot measured, or (robot None) the broadcast wind; `clock` as for log_gas."""
        u, v = float(wind[0]), float(wind[1])
        msg = {"robot": robot or "", "t": float(t if clock is None else clock), "u": u, "v": v, "speed_mps": math.hypot(u, v),
               "direction_rad": math.atan2(v, u)}
        ns = self.ns(t)
        with self._lock:
            if robot is None:
                self._swarm_wind.log(msg, log_time=ns)
                return
            ch = self._robot(robot)
            if ch is not None:
                ch.wind.log(msg, log_time=ns)

    def log_status(self, t: float, robot: str, status: dict) -> None:
        ns = self.ns(t)
        with self._lock:
            ch = self._robot(robot)
            if ch is not None:
                ch.status.log(dict(status), log_time=ns)

    def log_event(self, t: float, robot: str, kind: str, detail: str = "") -> None:
        ns = self.ns(t)
        level = getattr(fm.LogLevel, _LOG_LEVEL.get(kind, "Info"))
        msg = fm.Log(timestamp=_ts(ns), level=level, message=f"{kind}: {detail}" if detail else kind, name=robot)
        with self._lock:
            self._events.log(msg, log_time=ns)

    def log_scene(self, t: float, robots: dict[str, dict]) -> None:
        """`robots`: id -> {"pose": [x,y,th], "wind": [u,v], "detection": bool, "gas": float}."""
        ns = self.ns(t)
        entities = []
        for r, d in robots.items():
            x, y, _th = (float(v) for v in d["pose"])
            wind = d.get("wind")
            u, v = (0.0, 0.0) if wind is None else (float(wind[0]), float(wind[1]))
            speed = math.hypot(u, v)
            det = bool(d.get("detection"))
            red = fm.Color(r=0.9, g=0.1, b=0.1, a=0.9)
            blue = fm.Color(r=0.15, g=0.35, b=0.85, a=0.9)
            arrows = [fm.ArrowPrimitive(pose=_pose(x, y, math.atan2(v, u)), shaft_length=max(0.05, 0.3 * speed),
                                        shaft_diameter=0.02, head_length=0.06, head_diameter=0.06,
                                        color=fm.Color(r=0.1, g=0.6, b=0.2, a=0.8))] if speed > 0 else []
            entities.append(fm.SceneEntity(
                timestamp=_ts(ns), frame_id=FRAME, id=f"robot/{r}", arrows=arrows,
                spheres=[fm.SpherePrimitive(pose=_pose(x, y, 0.0), size=fm.Vector3(x=0.2, y=0.2, z=0.2),
                                            color=red if det else blue)],
                texts=[fm.TextPrimitive(pose=_pose(x, y + 0.25, 0.0), billboard=True, font_size=12.0,
                                        scale_invariant=True, color=fm.Color(r=0.1, g=0.1, b=0.1, a=1.0),
                                        text=f"{r} {float(d.get('gas') or 0.0):.3g}")]))
        with self._lock:
            self._scene.log(fm.SceneUpdate(entities=entities), log_time=ns)

    # ------------------------------------------------------------------ composites
    def log_state(self, t: float, st: dict, scene: bool = True) -> None:
        """A validated state message (swarmd.messages): pose, gas, wind and its scene entity."""
        r = st["robot"]
        self.log_pose(t, r, st["pose"])
        self.log_gas(t, r, st["gas"], st["detection"], clock=st["t"])
        self.log_wind(t, r, st["wind"], clock=st["t"])
        if scene:
            self.log_scene(t, {r: st})

    def log_observation(self, robot: str, obs, t: float | None = None) -> None:
        """A swarmd.driver.Observation: pose, scan, gas, wind (at obs.t unless `t` is given)."""
        t = obs.t if t is None else t
        self.log_pose(t, robot, obs.pose)
        angles = list(obs.range_angles)
        if len(angles):
            step = (angles[-1] - angles[0]) / (len(angles) - 1) if len(angles) > 1 else 0.0
            self.log_scan(t, robot, obs.ranges, angles[0], step)
        self.log_gas(t, robot, obs.gas, obs.detection)
        self.log_wind(t, robot, obs.wind)

    def log_world(self, world, events: list[dict] | None = None) -> None:
        """Every robot of a sim World as it observes itself now, one scene, and the events of
        `events` not logged yet (an append-only list such as SimServer.events)."""
        t = float(world.t)
        scene = {}
        every = world.observe_all() if hasattr(world, "observe_all") else {r: world.observe(r) for r in world.robot_ids}
        for r, obs in every.items():
            self.log_observation(r, obs, t)
            scene[r] = {"pose": obs.pose, "wind": obs.wind, "detection": obs.detection, "gas": obs.gas}
        if scene:
            self.log_scene(t, scene)
        if events is not None:
            self.log_new_events(events)

    def log_new_events(self, events: list[dict]) -> None:
        """Log the events of an append-only list that were not logged yet (each at its own t)."""
        new = events[self._events_logged:]
        self._events_logged = len(events)
        for e in new:
            self.log_event(e["t"], e["robot"], e["kind"], e.get("detail", ""))


class SwarmRecording(SwarmLog):
    """A SwarmLog written to an MCAP file; close() (or the with-block) finishes the file."""

    def __init__(self, path: str | Path, *, epoch_s: float = 0.0, allow_overwrite: bool = False,
                 max_robots: int = 4096, field: str = "--out"):
        """`field` names the option the path came from in error messages (e.g. "--mcap")."""
        super().__init__(foxglove.Context(), epoch_s=epoch_s, max_robots=max_robots)
        self.path = Path(path)
        if self.path.is_dir():
            raise ConfigError(field, str(path), "is a directory")
        if self.path.exists() and not allow_overwrite:
            raise ConfigError(field, str(path), "exists already (give another name, or --force)")
        try:
            self._writer = foxglove.open_mcap(str(self.path), allow_overwrite=allow_overwrite, context=self.ctx)
        except Exception as exc:  # FoxgloveError: no such directory, permission denied
            raise ConfigError(field, str(path), f"cannot write an MCAP file there ({exc})") from None

    def close(self) -> None:
        with self._lock:
            if self._writer is not None:
                self._writer.close()
                self._writer = None

    def __enter__(self) -> "SwarmRecording":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
