"""`swarm record --out FILE.mcap`: record any live swarm from Zenoh into an MCAP file.

    swarm record --out run.mcap [--seconds S] [--force] [--endpoint E] [--swarm S] ...

Records every robot's reported pose, gas reading and wind, its statuses, the agents' events and
robots joining / leaving (as foxglove.Log messages), the broadcast wind, and laser scans when the
swarm is simulated (the sim's observations carry them; a hardware robot's scans stay on the
robot). Channels and schemas are those of swarmd/cli/mcap_log.py; every message is stamped with
the wall-clock time it was received. Runs until --seconds pass, Ctrl-C or SIGTERM, then finishes
the file and prints what it wrote. Malformed messages are counted by cause and skipped.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from swarmd import keys
from swarmd.cli.connect import add_connection_arguments, find_swarm, open_console_session
from swarmd.cli.live import SwarmView
from swarmd.cli.mcap_log import SwarmLog, SwarmRecording


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seconds={text!r}: not a number") from None
    if not 0 < v <= 7 * 86400:
        raise argparse.ArgumentTypeError(f"--seconds={text!r}: must be > 0 and at most a week")
    return v


def register(subparsers) -> None:
    p = subparsers.add_parser("record", help="record a live swarm into an MCAP file (opens in Foxglove)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="MCAP file to write")
    p.add_argument("--seconds", type=_seconds, default=None, help="stop after this long (default: until Ctrl-C)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    add_connection_arguments(p)
    p.set_defaults(func=cmd_record)


class Recorder:
    """Feeds a SwarmView's messages (and the sim's laser scans) into a SwarmLog: an MCAP file
    (`swarm record`) or Foxglove's live server (`swarm watch --foxglove`). With `view` given,
    it listens to that view instead of making its own (close() then leaves the view open)."""

    def __init__(self, session, swarm: str, rec: SwarmLog, view: SwarmView | None = None):
        self.rec = rec
        self.counts: dict[str, int] = {}
        self._own_view = view is None
        self.view = SwarmView(session, swarm) if view is None else view
        self.view.listeners.append(self.on_message)
        self._scans = session.declare_subscriber(keys.sim_obs(swarm, "*"), self._on_obs)

    def _count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def on_message(self, kind: str, robot: str, msg: dict) -> None:
        now = time.time()
        rec = self.rec
        if kind == "state":
            rec.log_state(now, msg)
        elif kind == "status":
            rec.log_status(now, robot, msg)
        elif kind == "event":
            rec.log_event(now, robot, msg["kind"], msg["detail"])
        elif kind == "ack":
            rec.log_event(now, robot, "ack", f"{msg.get('cmd')} {msg.get('id')} ok={msg.get('ok')} {msg.get('detail', '')}".strip())
        elif kind == "token":
            rec.log_event(now, robot, "online" if msg["alive"] else "offline")
        elif kind == "wind":
            rec.log_wind(now, None, msg["wind"])
        self._count(kind)

    def _on_obs(self, sample) -> None:
        from drivers.sim_protocol import decode_obs
        from swarmd.errors import BadMessage

        robot = keys.robot_of(str(sample.key_expr))
        if robot not in self.view.robots:  # only robots the view knows (bounded), never forged ids
            self.view.drops.add("sim_obs:unknown_robot")
            return
        try:
            obs = decode_obs(sample.payload.to_bytes())
        except BadMessage as exc:
            self.view.drops.add(f"sim_obs:{exc.cause}")
            return
        except Exception:
            self.view.drops.add("sim_obs:bad_payload")
            return
        angles = obs.range_angles
        if len(angles):
            step = float(angles[1] - angles[0]) if len(angles) > 1 else 0.0
            self.rec.log_scan(time.time(), robot, obs.ranges, float(angles[0]), step)
            self._count("scan")

    def close(self) -> None:
        try:
            self._scans.undeclare()
        except Exception:
            pass
        if self._own_view:
            self.view.close()
        elif self.on_message in self.view.listeners:
            self.view.listeners.remove(self.on_message)


def cmd_record(args) -> int:
    session = open_console_session(args)
    try:
        swarm, live = find_swarm(session, args)
        stop = threading.Event()
        previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            with SwarmRecording(args.out, allow_overwrite=args.force) as rec:
                recorder = Recorder(session, swarm, rec)
                t0 = time.monotonic()
                print(f"swarm record: recording swarm {swarm} ({len(live)} robots) into {args.out}; "
                      "stop with Ctrl-C", file=sys.stderr, flush=True)
                try:
                    stop.wait(args.seconds)
                finally:
                    recorder.close()
                elapsed = time.monotonic() - t0
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
    finally:
        session.close()
    counts = recorder.counts
    drops = recorder.view.drops.snapshot()
    robots = len(recorder.view.robots)
    print(f"swarm record: wrote {args.out}: {sum(counts.values())} messages from {robots} robots in {elapsed:.1f} s ("
          + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) + ")", file=sys.stderr)
    if drops:
        print(f"swarm record: skipped {sum(drops.values())} malformed messages: "
              + ", ".join(f"{k}={v}" for k, v in drops.items()), file=sys.stderr)
    return 0
