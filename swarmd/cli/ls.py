"""`swarm ls`: the live robots of a swarm, from their liveliness tokens, states and statuses.

    swarm ls [--json] [--watch] [--robot R ...] [--endpoint E] [--zenoh-config F] [--swarm S]

One line per robot holding a token: pose, wind, gas reading, detection, running / stopped /
e-stopped, active faults, battery (when its status carries one), the messages that robot
dropped, and how long ago it was last heard. It listens for --listen seconds (default 1.5: a
status comes once a second) before printing. --watch prints again every second until Ctrl-C
(with --json: one JSON document per line). Malformed messages are counted and skipped; their
count is the last line ("console dropped ...").
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from swarmd.cli.connect import add_connection_arguments, find_swarm, open_console_session
from swarmd.cli.live import SwarmView


def _listen(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--listen={text!r}: not a number") from None
    if not 0 <= v <= 60:
        raise argparse.ArgumentTypeError(f"--listen={text!r}: must be from 0 to 60 s")
    return v


def register(subparsers) -> None:
    p = subparsers.add_parser("ls", help="list the live robots of a swarm (pose, wind, gas, mode, faults, ...)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", action="store_true", help="print JSON (with --watch: one document per line)")
    p.add_argument("--watch", action="store_true", help="print again every second until Ctrl-C")
    p.add_argument("--robot", action="append", default=None, help="only this robot (repeat for more)")
    p.add_argument("--listen", type=_listen, default=1.5, metavar="S",
                   help="seconds to gather states and statuses before printing (default 1.5)")
    add_connection_arguments(p)
    p.set_defaults(func=cmd_ls)


# ---------------------------------------------------------------- formatting
def _num(v, fmt: str) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def _battery(b) -> str:
    if not isinstance(b, dict):
        return "-"
    if isinstance(b.get("percent"), (int, float)):
        return f"{b['percent']:.0f}%"
    if isinstance(b.get("voltage_v"), (int, float)):
        return f"{b['voltage_v']:.1f}V"
    return "-"


COLUMNS = ("ROBOT", "MODE", "X", "Y", "HEAD", "WIND", "GAS", "DET", "FAULTS", "BATT", "DROPS", "HEARD")


def table_lines(rows: list[dict]) -> list[str]:
    """The human table of `swarm ls` (one header line, one line per robot)."""
    cells = []
    for r in rows:
        pose, wind = r.get("pose"), r.get("wind")
        if wind:
            speed = math.hypot(wind[0], wind[1])
            wind_txt = f"{speed:.2f}m/s@{math.degrees(math.atan2(wind[1], wind[0])):.0f}"
        else:
            wind_txt = "-"
        mode = r["mode"]
        if mode == "running" and r.get("moving_allowed") is False:
            mode = "running(held)"  # v2 status: running, but not allowed to move (e.g. no heartbeat)
        cells.append([
            r["robot"], mode,
            _num(pose[0] if pose else None, ".2f"), _num(pose[1] if pose else None, ".2f"),
            _num(math.degrees(pose[2]) if pose else None, ".0f"),
            wind_txt, _num(r.get("gas"), ".4g"),
            "-" if r.get("detection") is None else ("YES" if r["detection"] else "no"),
            ",".join(r.get("faults") or []) or "-", _battery(r.get("battery")),
            _num(r.get("dropped_messages"), "d"),
            "-" if r.get("last_heard_s") is None else f"{r['last_heard_s']:.1f}s",
        ])
    widths = [max(len(h), *(len(c[i]) for c in cells)) if cells else len(h) for i, h in enumerate(COLUMNS)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(COLUMNS, widths)).rstrip()]
    lines += ["  ".join(v.ljust(w) for v, w in zip(c, widths)).rstrip() for c in cells]
    return lines


def _footer(snap: dict) -> list[str]:
    drops = snap["console_drops"]
    if not drops:
        return []
    return [f"console dropped {sum(drops.values())} malformed messages: "
            + ", ".join(f"{k}={v}" for k, v in drops.items())]


# ---------------------------------------------------------------- command
def cmd_ls(args) -> int:
    session = open_console_session(args)
    try:
        swarm, live = find_swarm(session, args, args.robot)
        with SwarmView(session, swarm) as view:
            want = args.robot
            # gather: every live robot has a state and a status, or --listen passes
            def complete(v: SwarmView) -> bool:
                rows = v.rows(want)
                return bool(rows) and all(r["pose"] is not None and r["mode"] != "unknown" for r in rows)

            view.wait(lambda v: set(want or live) <= set(v.live()), args.timeout)
            view.wait(complete, args.listen)
            while True:
                snap = view.snapshot(want)
                if args.json:
                    print(json.dumps(snap, separators=(",", ":") if args.watch else None,
                                     indent=None if args.watch else 2), flush=True)
                else:
                    if args.watch and sys.stdout.isatty():
                        print("\033[H\033[J", end="")
                    print(f"swarm {swarm}: {len([r for r in snap['robots'] if r['alive']])} live robots")
                    print("\n".join(table_lines(snap["robots"]) + _footer(snap)), flush=True)
                if not args.watch:
                    return 0
                time.sleep(1.0)
                if not args.json and not sys.stdout.isatty():
                    print()
    finally:
        session.close()
