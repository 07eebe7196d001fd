"""`swarmd --config robot.toml`: the robot agent daemon (one per robot; systemd runs it on hardware)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

from swarmd.errors import ConfigError, SwarmdError


def _device_paths(table, prefix: str = "driver") -> list[tuple[str, str]]:
    """Every serial device the [driver] table names (any `port` entry), as (field, path)."""
    out = []
    if isinstance(table, dict):
        for key, value in table.items():
            if key == "port" and isinstance(value, str):
                out.append((f"{prefix}.port", value))
            elif isinstance(value, (dict, list)):
                out += _device_paths(value, f"{prefix}.{key}")
    elif isinstance(table, list):
        for i, value in enumerate(table):
            out += _device_paths(value, f"{prefix}[{i}]")
    return out


def check(cfg, config_path: str) -> str:
    """`swarmd --check`: every file the config names is read (size-limited) and validated, or a
    ConfigError names the first bad one. Returns the one "ok" line.

    Checked: the law file, the Zenoh config file and every file it names (credentials
    dictionary, TLS certificates and keys), the password file and TLS files of [zenoh], and the
    files of the [driver] table (its kind's `files`). Serial devices are not required: a robot
    may boot with one unplugged; they are listed in the "ok" line instead.
    """
    from drivers.gas import calibration
    from swarmd import files
    from swarmd.driver import driver_kind
    from swarmd.law import resolve_law
    from swarmd.zenoh_config import check_files

    checked: list[str] = []
    if cfg.law.name not in (None, "", "eq9", "eq8", "default"):
        resolve_law(cfg.law.name, field="law.name")
        checked.append(f"law.name={cfg.law.name}")
    for field, path, _kind in check_files(cfg.zenoh):
        checked.append(f"{field}={path}")
    content_checks = {"driver.gas.calibration": lambda path, field: calibration.load(path, field)}
    for field, path in driver_kind(cfg.driver).files(cfg.driver):
        if field in content_checks:
            content_checks[field](path, field)
        else:
            files.read_bytes(path, field)
        checked.append(f"{field}={path}")
    devices = _device_paths(cfg.driver)
    line = f"swarmd: {config_path}: ok (robot {cfg.robot_id}, swarm {cfg.swarm_id}, driver {cfg.driver['kind']})"
    line += "; files checked: " + (", ".join(checked) if checked else "none named")
    if devices:
        line += "; devices not checked (may be unplugged at boot): " + ", ".join(f"{f}={p}" for f, p in devices)
    return line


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
            print(check(cfg, args.config))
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
