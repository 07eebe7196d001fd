"""`swarm router`: a Zenoh router for infrastructure networks and large swarms, run from Python.

No zenohd binary is packaged for our platforms, but a Python Zenoh session opened in router mode
routes for its clients and peers like zenohd does (see docs/deploy.md for the topologies):

    swarm router --config /etc/swarmd/zenoh/router-secure.json5
    swarm router --listen tcp/0.0.0.0:7447

It prints its id and endpoints, tells systemd it is ready (Type=notify, with the watchdog fed from
its main loop), and runs until SIGINT or SIGTERM. Nothing from the config is printed besides the
endpoints: a config may hold a password or key paths.
"""

from __future__ import annotations

import signal
import sys
import threading

from pydantic import ValidationError

from swarmd import sdnotify
from swarmd.errors import ConfigError, SwarmdError
from swarmd.zenoh_config import ZenohSettings, check_files, load_config_file, open_message, to_zenoh_config

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


class RouterError(SwarmdError):
    """The router session could not be opened (port in use, unreadable certificate, ...)."""


def _file_link_timings(path: str) -> tuple[dict, object]:
    """Lease and keep-alive the config file asks for, so that ZenohSettings' defaults do not override them.

    The file is read with a size limit and checked (swarmd.zenoh_config.load_config_file); its
    errors never quote it."""
    import json

    cfg = load_config_file(path, "--config")
    timings = {}
    for key, field in (("transport/link/tx/lease", "lease_ms"), ("transport/link/tx/keep_alive", "keep_alive")):
        try:
            value = json.loads(cfg.get_json(key))
        except Exception:
            value = None
        if isinstance(value, int):
            timings[field] = value
    return timings, cfg


def router_settings(config: str | None, listen: list[str], connect: list[str]) -> tuple[ZenohSettings, list[str]]:
    """Validated router settings and the endpoints it will listen on."""
    for field, endpoints in (("--listen", listen), ("--connect", connect)):
        for ep in endpoints:
            try:
                ZenohSettings(listen=[ep])
            except ValidationError as exc:
                raise ConfigError(field, ep, exc.errors()[0]["msg"].removeprefix("Value error, ")) from None
    fields: dict = {"mode": "router", "listen": list(listen), "connect": list(connect)}
    endpoints = list(listen)
    if config:
        timings, file_cfg = _file_link_timings(config)
        fields.update(timings, config_file=config)
        if not endpoints:
            import json

            endpoints = json.loads(file_cfg.get_json("listen/endpoints") or "[]") or []
            if isinstance(endpoints, dict):  # per-mode form {router: [...], peer: [...]}
                endpoints = endpoints.get("router", [])
    if not endpoints:
        fields["listen"] = endpoints = [DEFAULT_LISTEN]
    try:
        settings = ZenohSettings(**fields)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(p) for p in err["loc"])
        raise ConfigError(f"--config ({field})", config, err["msg"]) from None
    return settings, endpoints


def run_router(settings: ZenohSettings, endpoints: list[str], stop: threading.Event, out=sys.stdout) -> int:
    """Open the router session, announce it, and hold it open until `stop` is set."""
    import zenoh

    zenoh.init_log_from_env_or("error")
    try:
        cfg = to_zenoh_config(settings)
    except ConfigError as exc:
        if exc.field == "zenoh.config_file":
            raise ConfigError("--config", exc.value, exc.reason) from None
        raise
    try:
        session = zenoh.open(cfg)
    except Exception as exc:
        raise RouterError(f"cannot start the router on {', '.join(endpoints)}: {open_message(exc)}") from None
    try:
        zid = str(session.info.zid())
        print(f"swarm router: zid {zid}", file=out)
        for ep in endpoints:
            print(f"swarm router: listening on {ep}", file=out)
        print(f"swarm router: lease {settings.lease_ms} ms; stop with SIGINT or SIGTERM", file=out, flush=True)
        sdnotify.ready(f"routing on {', '.join(endpoints)}")
        feeder = sdnotify.WatchdogFeeder()
        tick = min(1.0, feeder.period_s / 4) if feeder.enabled else 1.0
        while not stop.wait(tick):
            feeder.tick()
        sdnotify.stopping()
    finally:
        session.close()
    print("swarm router: stopped", file=out, flush=True)
    return 0


def _handler(args) -> int:
    settings, endpoints = router_settings(args.config, args.listen, args.connect)
    # the credentials dictionary and TLS files the config names: one line before zenoh opens them
    check_files(settings, config_field="--config")
    stop = threading.Event()

    def _on_signal(signum, frame):
        stop.set()

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return run_router(settings, endpoints, stop)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def register(subparsers) -> None:
    p = subparsers.add_parser("router", help="run a Zenoh router (clients-around-a-router topology)")
    p.add_argument("--config", help="Zenoh JSON5 config, e.g. deploy/zenoh/router-secure.json5")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help=f"endpoint to listen on (repeatable; default: the config's, else {DEFAULT_LISTEN})")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="another router to connect to (repeatable)")
    p.set_defaults(func=_handler)
