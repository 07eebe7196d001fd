"""What the operator's station feeds a live swarm: wind, the heartbeat, pose fixes.

    swarm wind --speed U --dir RAD            a fixed wind (m/s; rad CCW from +x, where the air moves to)
    swarm wind --serial PORT [--heading RAD]  an NMEA 0183 MWV anemometer on this machine
    swarm heartbeat                           the dead-man heartbeat alone
    swarm pose --robot R X Y THETA            one robot stands at (X, Y) m facing THETA rad
    swarm pose --file poses.toml              the whole swarm (docs/deploy.md, "Known poses")

`swarm wind` publishes on swarm/<s>/wind at --rate (5 Hz: the agents call wind older than 3 s
stale) and, unless --no-heartbeat, the heartbeat too (the robots with a heartbeat timeout move only
while they hear one). Both run until SIGINT/SIGTERM or --seconds. `swarm pose` sends fixes that
the robots acknowledge; it exits 1 naming any robot that did not acknowledge or refused.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import tomllib
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from swarmd.cli.args import positive_float
from swarmd.cli.busargs import add_bus_arguments, open_bus, stop_on_signals
from swarmd.errors import ConfigError, config_error
from swarmd.keys import check_id

HEARTBEAT_PERIOD_S = 0.2


def _number(name: str):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}={text!r}: not a number") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name}={text!r}: must be finite")
        return v

    return parse


def _speed(text: str) -> float:
    v = _number("--speed")(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"--speed={text!r}: must be >= 0 (m/s)")
    return v


def _add_heartbeat_options(p) -> None:
    p.add_argument("--period", type=positive_float("--period"), default=HEARTBEAT_PERIOD_S,
                   help=f"heartbeat period, s (default {HEARTBEAT_PERIOD_S:g}; the robots' default timeout is 1 s)")
    p.add_argument("--source", default=None, help="heartbeat sender name (default: <command>-<host>-<pid>)")
    p.add_argument("--seconds", type=positive_float("--seconds"), default=None,
                   help="stop after this long (default: until SIGINT or SIGTERM)")


def register(subparsers) -> None:
    w = subparsers.add_parser("wind", help="publish the swarm's wind (fixed, or from an anemometer) and the heartbeat",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_bus_arguments(w)
    w.add_argument("--speed", type=_speed, default=None, help="fixed wind speed, m/s (>= 0)")
    w.add_argument("--dir", type=_number("--dir"), default=0.0,
                   help="fixed wind direction: where the air moves to, rad CCW from +x (default 0)")
    w.add_argument("--serial", metavar="PORT", default=None, help="NMEA 0183 MWV anemometer port (instead of --speed)")
    w.add_argument("--baud", type=int, default=4800, help="anemometer baud (default 4800)")
    w.add_argument("--heading", type=_number("--heading"), default=0.0,
                   help="the anemometer's bow (its 0 degrees) in the world frame, rad CCW from +x (default 0)")
    w.add_argument("--rate", type=positive_float("--rate"), default=5.0, help="wind messages per second (default 5)")
    w.add_argument("--no-heartbeat", action="store_true", help="publish the wind only")
    _add_heartbeat_options(w)
    w.set_defaults(func=run_wind)

    h = subparsers.add_parser("heartbeat", help="publish the dead-man heartbeat the robots must hear to move",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_bus_arguments(h)
    _add_heartbeat_options(h)
    h.set_defaults(func=run_heartbeat)

    p = subparsers.add_parser("pose", help="send pose fixes (one robot, or a file for the swarm); acknowledged",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_bus_arguments(p)
    p.add_argument("--robot", default=None, metavar="R", help="the robot (then X Y THETA)")
    p.add_argument("pose", nargs="*", type=_number("pose"), metavar="X Y THETA",
                   help="with --robot: x (m), y (m), theta (rad)")
    p.add_argument("--file", default=None, help="TOML with [poses] robot = [x, y, theta] (and an optional [arena])")
    p.add_argument("--arena", nargs=2, type=positive_float("--arena"), default=None, metavar=("WIDTH", "HEIGHT"),
                   help="every pose must lie in [0, WIDTH] x [0, HEIGHT] m")
    p.add_argument("--timeout", type=positive_float("--timeout"), default=3.0,
                   help="seconds to wait for the acknowledgements (default 3)")
    p.add_argument("--json", action="store_true", help="print the outcome as one JSON document")
    p.set_defaults(func=run_pose, command_name="pose")


# ----------------------------------------------------------------- long-running publishers

def _run_until(args, stop, tick=None) -> None:
    end = None if args.seconds is None else time.monotonic() + args.seconds
    while not stop.wait(0.2):
        if end is not None and time.monotonic() >= end:
            return
        if tick is not None:
            tick()


def _heartbeat(args, session, role: str):
    from swarmd.heartbeat import HeartbeatSender, default_source
    from swarmd.messages import TOKEN_PATTERN

    if args.source is not None and not TOKEN_PATTERN.match(args.source):
        raise ConfigError("--source", args.source, "must be 1-64 characters of [A-Za-z0-9_.:-]")
    return HeartbeatSender(session, args.swarm, source=args.source or default_source(role),
                           period_s=args.period).start()


def run_heartbeat(args) -> int:
    session = open_bus(args)
    hb = None
    try:
        with stop_on_signals() as stop:
            hb = _heartbeat(args, session, "heartbeat")
            print(f"swarm heartbeat: every {hb.period_s:g} s on swarm/{args.swarm}/heartbeat as {hb.source}; "
                  f"SIGINT or SIGTERM stops it", file=sys.stderr, flush=True)
            _run_until(args, stop)
    finally:
        if hb is not None:
            hb.stop()
        session.close()
    return 0


def _wind_source(args):
    """(source callable, description, closer)."""
    from swarmd.station import FixedWindSource

    if (args.speed is None) == (args.serial is None):
        raise ConfigError("--speed", args.speed, "give either --speed (a fixed wind) or --serial PORT (an anemometer)")
    if args.speed is not None:
        src = FixedWindSource(args.speed, args.dir)
        return src, f"{args.speed:g} m/s towards {args.dir:g} rad", lambda: None
    from drivers.wind import SerialAnemometer

    anemometer = SerialAnemometer(args.serial, args.baud, stale_after_s=max(2.0, 3.0 / args.rate))
    anemometer.open()  # DriverFault (one line) when the port is missing or refused
    pose = (0.0, 0.0, args.heading)

    def read():
        faults = anemometer.faults()
        if faults:
            return None, faults[0] + (f" ({anemometer.last_error})" if anemometer.last_error else "")
        return anemometer.latest(pose, (0.0, 0.0)), None

    return read, f"the anemometer on {args.serial} (bow at {args.heading:g} rad)", anemometer.close


def run_wind(args) -> int:
    from swarmd.station import WindSender

    source, what, close_source = _wind_source(args)
    session = None
    sender = hb = None
    try:
        session = open_bus(args)

        def gap(why: str) -> None:
            if why:
                print(f"swarm wind: no wind reading ({why}): publishing nothing", file=sys.stderr, flush=True)
            else:
                print("swarm wind: readings are back", file=sys.stderr, flush=True)

        with stop_on_signals() as stop:
            sender = WindSender(session, args.swarm, source, rate_hz=args.rate, on_gap=gap).start()
            if not args.no_heartbeat:
                hb = _heartbeat(args, session, "wind")
            print(f"swarm wind: {what} on swarm/{args.swarm}/wind at {args.rate:g} Hz"
                  + ("" if hb is None else f", heartbeat every {hb.period_s:g} s as {hb.source}")
                  + "; SIGINT or SIGTERM stops it", file=sys.stderr, flush=True)
            _run_until(args, stop)
    finally:
        for ent in (hb, sender):
            if ent is not None:
                ent.stop()
        close_source()
        if session is not None:
            session.close()
    return 0


# ----------------------------------------------------------------- pose fixes

class _Arena(BaseModel):
    model_config = ConfigDict(extra="forbid")
    width_m: float = Field(gt=0, allow_inf_nan=False)
    height_m: float = Field(gt=0, allow_inf_nan=False)


class PoseFile(BaseModel):
    """poses.toml: [poses] robot = [x, y, theta] (m, m, rad) and an optional [arena]."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    arena: _Arena | None = None
    poses: dict[str, tuple[float, float, float]] = Field(min_length=1)


def load_pose_file(path: str) -> PoseFile:
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError("--file", path, "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError("--file", path, f"cannot read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("--file", path, f"not valid TOML ({exc})") from None
    try:
        pf = PoseFile.model_validate(data)
    except ValidationError as exc:
        raise config_error(exc, data) from None
    for robot in pf.poses:
        check_id(f"poses.{robot}", robot)
    return pf


def check_in_arena(poses: dict, arena: tuple[float, float] | None, origin: str) -> None:
    """Every (x, y) within [0, width] x [0, height]; a ConfigError names the first that is not."""
    if arena is None:
        return
    w, h = arena
    for robot, (x, y, _th) in poses.items():
        if not (0.0 <= x <= w and 0.0 <= y <= h):
            raise ConfigError(f"{origin}{robot}", [x, y], f"outside the arena [0, {w:g}] x [0, {h:g}] m")


def poses_from_args(args) -> tuple[dict[str, tuple[float, float, float]], tuple[float, float] | None, str]:
    if args.file and (args.robot or args.pose):
        raise ConfigError("--file", args.file, "give either --file or --robot R X Y THETA, not both")
    if args.file:
        pf = load_pose_file(args.file)
        arena = tuple(args.arena) if args.arena else ((pf.arena.width_m, pf.arena.height_m) if pf.arena else None)
        return dict(pf.poses), arena, "poses."
    if not args.robot:
        raise ConfigError("--robot", None, "give --robot R X Y THETA or --file poses.toml")
    check_id("--robot", args.robot)
    if len(args.pose) != 3:
        raise ConfigError("pose", args.pose, "--robot R needs X Y THETA (m, m, rad)")
    return {args.robot: tuple(args.pose)}, (tuple(args.arena) if args.arena else None), "--robot "


def run_pose(args) -> int:
    from swarmd.cli.steer import report
    from swarmd.heartbeat import default_source
    from swarmd.station import Commander

    poses, arena, origin = poses_from_args(args)
    check_in_arena(poses, arena, origin)
    session = open_bus(args)
    try:
        commander = Commander(session, args.swarm, source=default_source("pose"))
        commander.check_robots(sorted(poses), "--robot" if args.robot else "poses")
        outcome = commander.pose_fixes(poses, timeout_s=args.timeout)
        commander.close()
    finally:
        session.close()
    return report(args, outcome)
