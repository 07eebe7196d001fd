"""`swarm estop`, `swarm start`, `swarm stop`, `swarm params`: acknowledged commands to a live swarm.

    swarm estop  [--robot R ...] [--timeout 5]   wheels stop at once (latched until `swarm start`)
    swarm start  [--robot R ...]                  move (releases an e-stop)
    swarm stop   [--robot R ...]                  hold still
    swarm params [--robot R ...] [--d1 M|law] [--formation line|hyperball] [--upwind on|off] [--set K=V ...]

Each sends its command with an id, re-sends it to every robot that has not acknowledged until
all have or --timeout passes, prints one line per robot and exits 0 only when every robot
acknowledged and none refused (1 otherwise, naming them). Without --robot the command goes to
every robot holding a liveliness token; an e-stop also reaches robots that appear while it is
being sent, and the heartbeat this command publishes meanwhile carries it (robots whose link comes
back after the command ended learn it from the heartbeat of the supervisor or `swarm wind`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from swarmd.cli.args import positive_float
from swarmd.cli.busargs import add_bus_arguments, open_bus
from swarmd.errors import ConfigError

DEFAULT_TIMEOUT_S = {"estop": 5.0, "start": 3.0, "stop": 3.0, "params": 3.0}
RESEND_S = {"estop": 0.1}


def _d1(text: str):
    if text == "law":
        return None  # nil: the spacing law
    return positive_float("--d1")(text)


def _setting(text: str) -> tuple[str, object]:
    key, sep, raw = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"--set={text!r}: expected KEY=VALUE")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw  # a bare word is a string (e.g. formation=line)
    if isinstance(value, float) and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"--set={text!r}: the value must be finite")
    if not (value is None or isinstance(value, (bool, int, float, str))):
        raise argparse.ArgumentTypeError(f"--set={text!r}: the value must be a number, a word, true/false or null")
    return key, value


def register(subparsers) -> None:
    helps = {"estop": "e-stop: wheels stop at once, latched until 'swarm start' (acknowledged, re-sent)",
             "start": "start moving (releases an e-stop); acknowledged by every robot",
             "stop": "hold still; acknowledged by every robot",
             "params": "change control parameters (D1, formation...); acknowledged or refused by every robot"}
    for cmd, text in helps.items():
        p = subparsers.add_parser(cmd, help=text, description=__doc__,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
        add_bus_arguments(p)
        p.add_argument("--robot", action="append", default=None, metavar="R",
                       help="only this robot (repeat for more; default: every live robot)")
        p.add_argument("--timeout", type=positive_float("--timeout"), default=DEFAULT_TIMEOUT_S[cmd],
                       help=f"seconds to wait for the acknowledgements (default {DEFAULT_TIMEOUT_S[cmd]:g})")
        p.add_argument("--json", action="store_true", help="print the outcome as one JSON document")
        if cmd == "params":
            p.add_argument("--d1", type=_d1, default=argparse.SUPPRESS, metavar="M|law",
                           help="neighbour spacing D1 in m, or 'law' for D1 = f(U)")
            p.add_argument("--formation", choices=["line", "hyperball"], default=None)
            p.add_argument("--upwind", choices=["on", "off"], default=None, help="sweep up-wind (eq 17) once in line")
            p.add_argument("--set", type=_setting, action="append", default=[], metavar="KEY=VALUE",
                           help="any other control parameter (docs/control.md), e.g. --set mu1=2.5")
        p.set_defaults(func=run, command_name=cmd)


def params_from_args(args) -> dict:
    params: dict = dict(args.set)
    if hasattr(args, "d1"):
        params["d1_m"] = args.d1
    if args.formation:
        params["formation"] = args.formation
    if args.upwind:
        params["upwind"] = args.upwind == "on"
    if not params:
        raise ConfigError("params", None, "give at least one of --d1, --formation, --upwind, --set")
    return params


def run(args) -> int:
    from swarmd.heartbeat import HeartbeatSender, default_source
    from swarmd.station import Commander, new_id

    cmd = args.command_name
    params = params_from_args(args) if cmd == "params" else {}
    session = open_bus(args)
    latch: list = []
    try:
        commander = Commander(session, args.swarm, source=default_source("console"))
        robots = commander.check_robots(args.robot) if args.robot else None
        cid = new_id(cmd)

        def carry_on_heartbeat():
            # Once sent, the e-stop also rides on this command's heartbeat while the command runs.
            latch.append(HeartbeatSender(session, args.swarm, source=default_source("estop"), period_s=0.1,
                                         estop=cid).start())

        outcome = commander.control(cmd, robots, params=params, timeout_s=args.timeout,
                                    resend_s=RESEND_S.get(cmd, 0.25), cid=cid,
                                    after_first=carry_on_heartbeat if cmd == "estop" and robots is None else None)
        commander.close()
    finally:
        for hb in latch:
            hb.stop()
        session.close()
    return report(args, outcome)


def report(args, outcome) -> int:
    """Print one line per robot (or JSON); 0 when all acknowledged, 1 otherwise."""
    name = f"swarm {getattr(args, 'command_name', outcome.cmd)}"
    if args.json:
        print(json.dumps({"id": outcome.id, "cmd": outcome.cmd, "ok": outcome.ok, "missing": outcome.missing,
                          "refused": outcome.refused, "acks": outcome.acks,
                          "latency_s": outcome.latency_s}, sort_keys=True))
    else:
        for line in outcome.lines():
            print(line, flush=True)
    if not outcome.targets:
        raise ConfigError("--swarm", args.swarm, "no robot holds a liveliness token in this swarm "
                                                 "(check --swarm and --endpoint)")
    if outcome.missing:
        print(f"{name}: error: no acknowledgement within {args.timeout:g} s from {', '.join(outcome.missing)}",
              file=sys.stderr)
    if outcome.refused:
        print(f"{name}: error: refused by {', '.join(outcome.refused)}", file=sys.stderr)
    return 0 if outcome.ok else 1
