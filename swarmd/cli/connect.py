"""How the operator's console commands reach a swarm: one set of options, one way to open the
session, one way to find the swarm and its robots.

Every console command (`swarm ls`, `swarm watch`, `swarm record`) takes

    --endpoint tcp/HOST:PORT   a router (or a listening peer) to connect to (default tcp/127.0.0.1:7447)
    --zenoh-config FILE        a Zenoh JSON5 config (e.g. deploy/zenoh/client-tls.json5); --endpoint
                               then replaces its connect endpoints
    --user NAME --password-file FILE   credentials for a router with usrpwd authentication
    --swarm ID                 the swarm (default: the only swarm found)
    --timeout S                how long to wait for the router and for the swarm's robots (default 3)

Whatever goes wrong (nothing listens there, wrong credentials, a bad TLS file, no such swarm or
robot), the command ends with one line naming what failed within about --timeout seconds: the
console never inherits a config's "retry forever" (`connect.timeout_ms: -1`).
"""

from __future__ import annotations

import argparse
import re
import threading
from dataclasses import dataclass, field

from pydantic import ValidationError

from swarmd import keys
from swarmd.errors import ConfigError
from swarmd.zenoh_config import ZenohSettings, to_zenoh_config

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_TIMEOUT_S = 3.0
#: Liveliness replies are received by a callback, never the default handler (which holds 256
#: replies and hangs a query that matches more tokens: docs/operate.md, "At scale").
MAX_TOKENS = 100_000


def _timeout(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--timeout={text!r}: not a number") from None
    if not 0.1 <= v <= 60:
        raise argparse.ArgumentTypeError(f"--timeout={text!r}: must be from 0.1 to 60 s")
    return v


def add_connection_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("connection")
    g.add_argument("--endpoint", default=None,
                   help=f"Zenoh endpoint of a router or listening peer (default {DEFAULT_ENDPOINT}, "
                        "or the connect endpoints of --zenoh-config)")
    g.add_argument("--zenoh-config", default=None, metavar="FILE",
                   help="Zenoh JSON5 config (deploy/zenoh/*.json5): TLS, mode, endpoints")
    g.add_argument("--user", default=None, help="user name for a router with password authentication")
    g.add_argument("--password-file", default=None, metavar="FILE", help="file holding that user's password (first line)")
    g.add_argument("--swarm", default=None, help="swarm id (default: the only swarm that has robots)")
    g.add_argument("--timeout", type=_timeout, default=DEFAULT_TIMEOUT_S, metavar="S",
                   help=f"seconds to wait for the router and the swarm's robots (default {DEFAULT_TIMEOUT_S:g})")


def console_settings(args) -> ZenohSettings:
    """Validated session settings from the connection options (a client unless the file says otherwise)."""
    fields: dict = {}
    if args.zenoh_config:
        fields["config_file"] = args.zenoh_config
    if args.endpoint or not args.zenoh_config:
        fields["connect"] = [args.endpoint or DEFAULT_ENDPOINT]
        fields["mode"] = "client"
    if args.user or args.password_file:
        if not (args.user and args.password_file):
            raise ConfigError("--user/--password-file", args.user or args.password_file, "give both, or neither")
        fields.update(user=args.user, password_file=args.password_file)
    if args.swarm is not None:
        keys.check_id("--swarm", args.swarm)
    try:
        return ZenohSettings(gossip=False, **fields) if not args.zenoh_config else ZenohSettings(**fields)
    except ValidationError as exc:
        err = exc.errors()[0]
        name = {"connect": "--endpoint", "config_file": "--zenoh-config"}.get(str(err["loc"][0]), str(err["loc"][0]))
        raise ConfigError(name, args.endpoint, err["msg"].removeprefix("Value error, ")) from None


def _where(settings: ZenohSettings) -> str:
    return ",".join(settings.connect) or (f"--zenoh-config {settings.config_file}" if settings.config_file else "zenoh")


def open_console_session(args):
    """Open the console's Zenoh session; every failure is one ConfigError line within --timeout."""
    import zenoh

    settings = console_settings(args)
    try:
        cfg = to_zenoh_config(settings)
    except ConfigError as exc:
        if exc.field == "zenoh.config_file":
            raise ConfigError("--zenoh-config", exc.value, exc.reason) from None
        if exc.field == "zenoh.password_file":
            raise ConfigError("--password-file", exc.value, exc.reason) from None
        raise
    cfg.insert_json5("connect/timeout_ms", str(int(args.timeout * 1000)))
    cfg.insert_json5("connect/exit_on_failure", "true")
    zenoh.init_log_from_env_or("error")
    try:
        return zenoh.open(cfg)
    except Exception as exc:  # ZError: nothing there, refused credentials, TLS trouble
        detail = re.sub(r" at /\S+:\d+\.?$", "", str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        hint = " (check the address, --user/--password-file and the TLS files)" if "Timeout" in detail else ""
        raise ConfigError("--endpoint" if settings.connect else "--zenoh-config", _where(settings),
                          f"cannot open a Zenoh session within {args.timeout:g} s: {detail}{hint}") from None


@dataclass
class Membership:
    """Who holds a liveliness token right now: swarm id -> robot ids."""

    swarms: dict[str, set[str]] = field(default_factory=dict)


def live_tokens(session, timeout_s: float, swarm: str = "*") -> Membership:
    """Every robot token under swarm/<swarm>/robots/*, by a liveliness query with a callback handler."""
    import zenoh

    found = Membership()
    lock = threading.Lock()
    done = threading.Event()

    def on_reply(reply) -> None:
        try:
            key = str(reply.ok.key_expr)
        except Exception:  # an error reply carries no token
            return
        parts = key.split("/")
        if len(parts) != 4 or parts[0] != "swarm" or parts[2] != "robots":
            return
        if not (keys.ID_PATTERN.match(parts[1]) and keys.ID_PATTERN.match(parts[3])):
            return
        with lock:
            if sum(len(v) for v in found.swarms.values()) < MAX_TOKENS:
                found.swarms.setdefault(parts[1], set()).add(parts[3])

    session.liveliness().get(keys.liveliness_all(swarm), zenoh.handlers.Callback(on_reply, done.set),
                             timeout=timeout_s)
    done.wait(timeout_s + 1.0)
    with lock:
        return Membership({s: set(r) for s, r in found.swarms.items()})


def find_swarm(session, args, robots: list[str] | None = None) -> tuple[str, set[str]]:
    """The swarm to talk to (--swarm, or the only one found) and its live robots.

    No robots there, several swarms and no --swarm, or a --robot that is not live: ConfigError."""
    where = _where(console_settings(args))
    members = live_tokens(session, args.timeout, args.swarm or "*")
    if args.swarm:
        live = members.swarms.get(args.swarm, set())
        if not live:
            others = sorted(live_tokens(session, min(args.timeout, 1.0)).swarms)
            seen = f"; swarms seen there: {', '.join(others)}" if others else "; no swarm has robots there"
            raise ConfigError("--swarm", args.swarm, f"no robot of this swarm is live on {where}{seen}")
        swarm = args.swarm
    else:
        if not members.swarms:
            raise ConfigError("--endpoint", where, "no robot of any swarm is live there")
        if len(members.swarms) > 1:
            raise ConfigError("--swarm", None, f"several swarms on {where} ({', '.join(sorted(members.swarms))}): "
                              "name one")
        swarm, live = next(iter(members.swarms.items()))
    for r in robots or ():
        keys.check_id("--robot", r)
        if r not in live:
            raise ConfigError("--robot", r, f"not a live robot of swarm {swarm} (live: {', '.join(sorted(live))})")
    return swarm, live
