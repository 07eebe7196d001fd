"""The options every console command that talks to a live swarm takes, and its Zenoh session.

    --endpoint tcp/HOST:PORT   the router (or a peer) to connect to
    --zenoh-config FILE        a Zenoh JSON5 config (deploy/zenoh/*.json5: credentials, TLS, peer mode)
    --swarm ID                 the swarm id (the robots' swarm_id)

Without --zenoh-config the session is a client of --endpoint with scouting off. With it, the
file decides the mode and --endpoint is added to its connect list. Opening never waits more than
CONNECT_TIMEOUT_MS for an unreachable endpoint (a file's "retry forever" is overridden: a console
command must not hang); a failure is one ConfigError line.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import threading

from swarmd.errors import ConfigError
from swarmd.keys import check_id
from swarmd.zenoh_config import ZenohSettings, parser_message, to_zenoh_config

CONNECT_TIMEOUT_MS = 3000


def add_bus_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("swarm connection")
    g.add_argument("--endpoint", default=None, help="Zenoh endpoint to connect to, e.g. tcp/192.168.50.1:7447")
    g.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="Zenoh JSON5 config (e.g. /etc/swarmd/zenoh/client.json5 with credentials or TLS)")
    g.add_argument("--mode", choices=["client", "peer"], default=None,
                   help="session mode (default: client, or the --zenoh-config file's)")
    g.add_argument("--swarm", default="swarm", help="swarm id (default 'swarm', the agents' default swarm_id)")


def bus_settings(args) -> ZenohSettings:
    check_id("--swarm", args.swarm)
    endpoints = [args.endpoint] if args.endpoint else []
    try:
        if args.zenoh_config:
            extra = {"mode": args.mode} if args.mode else {}
            return ZenohSettings(config_file=args.zenoh_config, connect=endpoints, **extra)
        if not endpoints:
            raise ConfigError("--endpoint", None, "required (or give --zenoh-config)")
        return ZenohSettings(mode=args.mode or "client", connect=endpoints, gossip=False)
    except ValueError as exc:  # pydantic: a malformed endpoint
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError("--endpoint", args.endpoint, str(exc).splitlines()[-1].strip()) from None


def open_bus(args):
    """A Zenoh session for the console, or one ConfigError line naming what failed."""
    import zenoh

    settings = bus_settings(args)
    cfg = to_zenoh_config(settings)
    try:  # a console command never hangs on an unreachable router (client.json5 retries forever)
        current = cfg.get_json("connect/timeout_ms")
        if not (current.isdigit() and 0 < int(current) <= 10 * CONNECT_TIMEOUT_MS):
            cfg.insert_json5("connect/timeout_ms", str(CONNECT_TIMEOUT_MS))
    except Exception:
        pass
    try:
        return zenoh.open(cfg)
    except Exception as exc:
        where = args.endpoint or args.zenoh_config
        raise ConfigError("--endpoint" if args.endpoint else "--zenoh-config", where,
                          f"cannot open a Zenoh session: {parser_message(exc)}") from None


@contextlib.contextmanager
def stop_on_signals():
    """An event set by SIGINT or SIGTERM while the block runs (long-running commands end
    cleanly, exit 0); the previous handlers come back afterwards."""
    ev = threading.Event()
    old = {sig: signal.signal(sig, lambda *_: ev.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield ev
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
