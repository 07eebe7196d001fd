"""`swarmd --config robot.toml`: the robot agent daemon (one per robot; systemd runs it on hardware)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

from swarmd.errors import ConfigError, SwarmdError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="swarmd", description="The swarmd robot agent.")
    ap.add_argument("--config", required=True, help="agent TOML file (see deploy/robot.example.toml)")
    ap.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    ap.add_argument("--check", action="store_true", help="validate the config and exit")
    args = ap.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")

    import drivers  # noqa: F401  (adds the driver kinds to the core's table)
    from swarmd.agent import Agent
    from swarmd.config import load_config

    try:
        cfg = load_config(args.config)
        if args.check:
            print(f"swarmd: {args.config}: ok (robot {cfg.robot_id}, swarm {cfg.swarm_id}, driver {cfg.driver['kind']})")
            return 0
        agent = Agent(cfg)
        agent.start()
    except ConfigError as exc:
        print(f"swarmd: error: {exc}", file=sys.stderr)
        return 2
    except SwarmdError as exc:
        print(f"swarmd: error: {exc}", file=sys.stderr)
        return 1

    def on_signal(signum, _frame):
        agent.driver.stop()  # wheels first, then leave the loop
        agent.stopping.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    worker = threading.Thread(target=agent.run, name="swarmd-loop", daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(0.2)
    agent.close()
    return 1 if agent.crashed else 0


if __name__ == "__main__":
    sys.exit(main())
