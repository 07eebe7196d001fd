"""A swarm member's bus presence, run inside a network namespace by the netns tests.

It opens its session the way the agent does (ZenohSettings -> to_zenoh_config, from a shipped
JSON5 file), declares the robot's liveliness token, publishes state at 10 Hz, and prints every
liveliness change it sees as 'PUT <key> <monotonic>' / 'DELETE <key> <monotonic>' lines.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

import msgpack
import zenoh

from swarmd import keys
from swarmd.zenoh_config import ZenohSettings, to_zenoh_config


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", required=True)
    ap.add_argument("--mode", required=True)
    ap.add_argument("--robot", required=True)
    ap.add_argument("--swarm", default="lab")
    ap.add_argument("--interface")
    args = ap.parse_args()
    settings = ZenohSettings(mode=args.mode, config_file=args.config, multicast_interface=args.interface)
    session = zenoh.open(to_zenoh_config(settings))
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())

    lock = threading.Lock()

    def say(line: str) -> None:  # whole lines only: callbacks run on Zenoh threads
        with lock:
            sys.stdout.write(line + "\n")
            sys.stdout.flush()

    def on_token(sample):
        kind = "PUT" if sample.kind == zenoh.SampleKind.PUT else "DELETE"
        say(f"{kind} {sample.key_expr} {time.monotonic():.3f}")

    # keep every declaration referenced: a dropped token is undeclared at once
    watcher = session.liveliness().declare_subscriber(keys.liveliness_all(args.swarm), on_token, history=True)
    token = session.liveliness().declare_token(keys.liveliness(args.swarm, args.robot))
    pub = session.declare_publisher(keys.state(args.swarm, args.robot))
    say(f"READY {args.robot} {time.monotonic():.3f}")
    seq = 0
    while not stop.wait(0.1):
        seq += 1
        pub.put(msgpack.packb({"v": 1, "robot": args.robot, "seq": seq, "t": time.monotonic()}))
    token.undeclare()
    watcher.undeclare()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
