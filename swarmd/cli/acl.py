"""`swarm acl`: a router config that binds every identity to the keys it may publish.

    swarm acl --robots robot01,robot02,robot03 --credentials /etc/swarmd/zenoh/credentials.txt \\
              --out /etc/swarmd/zenoh/router-secure.json5
    swarm acl --robots robot01,robot02 --mtls --tls-dir /etc/swarmd/tls --out router-mtls.json5

Access control at the router, default deny:

* robot R publishes only under its own keys: swarm/*/robots/R/{state/**,event,status,ack} and its
  liveliness token swarm/*/robots/R. robot01 cannot speak as robot02;
* the supervisor identities (--supervisor, default "supervisor") alone publish control and e-stop
  (swarm/*/control, swarm/*/robots/*/control), the heartbeat, the broadcast wind and pose fixes;
* a localisation service (--localisation NAME, optional) publishes pose fixes only;
* observers (--observers, default "observer") only read;
* everyone may subscribe to, query the tokens of, and receive swarm/**.

With --credentials (password authentication) identities are user names: the file holds one
"user:password" line per identity. An existing file must name every identity; with
--make-credentials a missing one is created with a random password per identity (mode 0600;
passwords are never printed), and --password-dir DIR also writes DIR/<user>.password for each
(the robot config's `zenoh.password_file`). With --mtls identities are certificate common names (`swarm certs issue`).
--swarm restricts every rule to one swarm id. The shipped deploy/zenoh/router-secure.json5 and
router-mtls.json5 are this command's output for robot01..robot03 (a test keeps them so).
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
from pathlib import Path

from swarmd import keys
from swarmd.errors import ConfigError

DEFAULT_CREDENTIALS = "/etc/swarmd/zenoh/credentials.txt"
DEFAULT_TLS_DIR = "/etc/swarmd/tls"
#: What a robot may publish under its own root, besides its token (docs/protocol.md).
ROBOT_KEYS = (keys.state_own, keys.event, keys.status, keys.ack)
#: The supervisor's keys: control (start/stop/e-stop/params), the dead-man heartbeat, wind, pose fixes.
SUPERVISOR_KEYS = (
    keys.control, lambda s: keys.robot_control(s, "*"), keys.heartbeat, keys.wind, lambda s: keys.pose_fix(s, "*"),
)
READ = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
DELIVER = ["put", "delete", "liveliness_token", "declare_subscriber"]


def _ids(field: str, text: str | list[str]) -> list[str]:
    names = [n.strip() for n in (text.split(",") if isinstance(text, str) else text) if n.strip()]
    for n in names:
        keys.check_id(field, n)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ConfigError(field, ",".join(dup), "named twice")
    return names


def access_control(robots: list[str], *, supervisors: list[str], observers: list[str],
                   localisers: list[str] = (), swarm: str = "*", by: str = "usernames") -> dict:
    """The `access_control` section; `by` is "usernames" (usrpwd) or "cert_common_names" (mTLS)."""
    everyone = [*robots, *supervisors, *observers, *localisers]
    if len(set(everyone)) != len(everyone):
        dup = sorted({n for n in everyone if everyone.count(n) > 1})
        raise ConfigError("identities", ",".join(dup), "one identity cannot have two roles")
    if not robots:
        raise ConfigError("--robots", "", "name at least one robot")
    root = f"swarm/{swarm}/**" if swarm != "*" else "swarm/**"
    rules = [
        {"id": "read-swarm", "permission": "allow", "flows": ["ingress"], "messages": READ, "key_exprs": [root]},
        {"id": "deliver-swarm", "permission": "allow", "flows": ["egress"], "messages": DELIVER, "key_exprs": [root]},
    ]
    subjects, policies = [], []
    for r in robots:
        rules.append({"id": f"publish-as-{r}", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
                      "key_exprs": [k(swarm, r) for k in ROBOT_KEYS]})
        rules.append({"id": f"token-of-{r}", "permission": "allow", "flows": ["ingress"],
                      "messages": ["liveliness_token"], "key_exprs": [keys.liveliness(swarm, r)]})
        subjects.append({"id": f"robot-{r}", by: [r]})
        policies.append({"rules": ["read-swarm", "deliver-swarm", f"publish-as-{r}", f"token-of-{r}"],
                         "subjects": [f"robot-{r}"]})
    rules.append({"id": "publish-supervisor", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
                  "key_exprs": [k(swarm) for k in SUPERVISOR_KEYS]})
    if supervisors:
        subjects.append({"id": "supervisor", by: list(supervisors)})
        policies.append({"rules": ["read-swarm", "deliver-swarm", "publish-supervisor"], "subjects": ["supervisor"]})
    if localisers:
        rules.append({"id": "publish-pose-fix", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
                      "key_exprs": [keys.pose_fix(swarm, "*")]})
        subjects.append({"id": "localisation", by: list(localisers)})
        policies.append({"rules": ["read-swarm", "deliver-swarm", "publish-pose-fix"], "subjects": ["localisation"]})
    if observers:
        subjects.append({"id": "observer", by: list(observers)})
        policies.append({"rules": ["read-swarm", "deliver-swarm"], "subjects": ["observer"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def router_config(acl: dict, *, listen: str, credentials: str | None = None, tls_dir: str | None = None) -> dict:
    link: dict = {"tx": {"lease": 2000, "keep_alive": 4}}
    transport: dict = {"link": link}
    if tls_dir is not None:
        d = tls_dir.rstrip("/")
        link["tls"] = {"root_ca_certificate": f"{d}/ca.pem", "listen_certificate": f"{d}/router.pem",
                       "listen_private_key": f"{d}/router.key", "enable_mtls": True}
    if credentials is not None:
        transport["auth"] = {"usrpwd": {"dictionary_file": credentials}}
    return {
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
        "transport": transport,
        "access_control": acl,
    }


def render(config: dict, command: str) -> str:
    """JSON5 text: a comment saying what the file is and how it was made, then the config."""
    mtls = "tls" in config["transport"]["link"]
    how = ("mutual TLS: identities are the certificates' common names (swarm certs issue NAME)" if mtls else
           "user/password authentication: identities are the user names of the credentials file")
    head = [
        "// swarmd: router with access control that binds each identity to the keys it may publish.",
        f"// Generated by:  {command}",
        "// Regenerate it with that command instead of editing it (docs/operate.md, \"Identities\").",
        f"// {how}.",
        "// Default deny. Robot R publishes only swarm/*/robots/R/{state/**,event,status,ack} and its token",
        "// swarm/*/robots/R; the supervisor alone publishes control, e-stop, heartbeat, wind and pose_fix;",
        "// a localisation service publishes pose_fix only; observers only read.",
        "//   swarm router --config THIS_FILE",
    ]
    return "\n".join(head) + "\n" + _dump(config) + "\n"


def _dump(v, indent: str = "") -> str:
    """JSON (valid JSON5) with maps one entry a line and short lists on one line, for reading."""
    inner = indent + "  "
    if isinstance(v, dict):
        if not v:
            return "{}"
        body = ",\n".join(f"{inner}{json.dumps(k)}: {_dump(x, inner)}" for k, x in v.items())
        return "{\n" + body + ",\n" + indent + "}"
    if isinstance(v, list):
        flat = "[" + ", ".join(json.dumps(x) for x in v) + "]"
        if all(not isinstance(x, (dict, list)) for x in v) and len(flat) + len(indent) <= 110:
            return flat
        return "[\n" + ",\n".join(inner + _dump(x, inner) for x in v) + ",\n" + indent + "]"
    return json.dumps(v)


# ---------------------------------------------------------------- credentials
def read_credentials(path: Path) -> dict[str, str]:
    from swarmd.files import read_text

    text = read_text(path, "--credentials")
    users: dict[str, str] = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        user, sep, pw = line.partition(":")
        if not sep or not keys.ID_PATTERN.match(user) or not pw:
            # never echo the line: it holds a password
            raise ConfigError("--credentials", f"{path}:{n}", "each line must be user:password")
        users[user] = pw
    return users


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)


def ensure_credentials(path: Path, identities: list[str], make: bool, password_dir: str | None, say) -> None:
    """Check that the credentials file names every identity, or make it (`make`) when missing."""
    if path.exists():
        users = read_credentials(path)
        missing = [i for i in identities if i not in users]
        if missing:
            raise ConfigError("--credentials", str(path), f"has no line for {', '.join(missing)} "
                              "(add user:password lines, or name a new file with --make-credentials)")
    elif not make:
        if password_dir:
            raise ConfigError("--password-dir", password_dir, f"needs the passwords: {path} does not exist "
                              "(add --make-credentials)")
        say(f"swarm acl: note: {path} does not exist here; the router needs it (--make-credentials makes one)")
        return
    else:
        if path.is_symlink():
            raise ConfigError("--credentials", str(path), "is a dangling symbolic link")
        users = {i: secrets.token_urlsafe(18) for i in identities}
        try:
            _write_private(path, "".join(f"{u}:{p}\n" for u, p in users.items()))
        except OSError as exc:
            raise ConfigError("--credentials", str(path), f"cannot create ({exc.strerror})") from None
        say(f"swarm acl: wrote random passwords for {len(users)} identities to {path} (mode 0600)")
    if password_dir:
        d = Path(password_dir)
        if not d.is_dir():
            raise ConfigError("--password-dir", password_dir, "no such directory")
        for i in identities:
            f = d / f"{i}.password"
            try:
                if f.exists() or f.is_symlink():
                    raise ConfigError("--password-dir", str(f), "exists already (never overwritten)")
                _write_private(f, users[i] + "\n")
            except OSError as exc:
                raise ConfigError("--password-dir", str(f), f"cannot create ({exc.strerror})") from None
        say(f"swarm acl: wrote {len(identities)} password files to {d} (mode 0600)")


# ---------------------------------------------------------------- command
def register(subparsers) -> None:
    p = subparsers.add_parser("acl", help="write a router config binding each robot to its own keys",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robots", required=True, help="robot ids, comma-separated (robot01,robot02,...)")
    p.add_argument("--supervisor", default="supervisor", help="supervisor identities, comma-separated (default supervisor)")
    p.add_argument("--observers", default="observer", help="read-only identities, comma-separated (default observer)")
    p.add_argument("--localisation", default="", help="identities of localisation services that publish pose fixes")
    p.add_argument("--swarm", default="*", help="restrict every rule to this swarm id (default: any swarm)")
    auth = p.add_mutually_exclusive_group(required=True)
    auth.add_argument("--credentials", metavar="FILE", help="usrpwd dictionary file the router reads (made if missing)")
    auth.add_argument("--mtls", action="store_true", help="identities are certificate common names (mutual TLS)")
    p.add_argument("--make-credentials", action="store_true",
                   help="with --credentials: create the file with a random password per identity if it is missing")
    p.add_argument("--password-dir", default=None, metavar="DIR",
                   help="with --credentials: also write DIR/<user>.password for each identity")
    p.add_argument("--tls-dir", default=DEFAULT_TLS_DIR, help=f"with --mtls: where ca.pem, router.pem/.key are (default {DEFAULT_TLS_DIR})")
    p.add_argument("--listen", default=None, help="router endpoint (default tcp/0.0.0.0:7447, tls/0.0.0.0:7447 with --mtls)")
    p.add_argument("--out", default="-", help="config file to write (default stdout)")
    p.set_defaults(func=cmd_acl)


def command_line(args) -> str:
    parts = ["swarm acl", f"--robots {','.join(_ids('--robots', args.robots))}"]
    for flag, value, default in (("--supervisor", args.supervisor, "supervisor"), ("--observers", args.observers, "observer"),
                                 ("--localisation", args.localisation, ""), ("--swarm", args.swarm, "*")):
        if value != default:
            parts.append(f"{flag} {value}")
    parts.append("--mtls" + (f" --tls-dir {args.tls_dir}" if args.tls_dir != DEFAULT_TLS_DIR else "") if args.mtls
                 else f"--credentials {args.credentials}")
    if args.listen:
        parts.append(f"--listen {args.listen}")
    return " ".join(parts)


def build(args) -> tuple[dict, list[str]]:
    """The router config for the parsed arguments, and every identity it names."""
    robots = _ids("--robots", args.robots)
    sups, obs, locs = (_ids(f, v) for f, v in (("--supervisor", args.supervisor), ("--observers", args.observers),
                                               ("--localisation", args.localisation)))
    if args.swarm != "*":
        keys.check_id("--swarm", args.swarm)
    acl = access_control(robots, supervisors=sups, observers=obs, localisers=locs, swarm=args.swarm,
                         by="cert_common_names" if args.mtls else "usernames")
    listen = args.listen or ("tls/0.0.0.0:7447" if args.mtls else "tcp/0.0.0.0:7447")
    from swarmd.zenoh_config import ZenohSettings
    from pydantic import ValidationError

    try:
        ZenohSettings(listen=[listen])
    except ValidationError as exc:
        raise ConfigError("--listen", listen, exc.errors()[0]["msg"].removeprefix("Value error, ")) from None
    cfg = router_config(acl, listen=listen, credentials=None if args.mtls else args.credentials,
                        tls_dir=args.tls_dir if args.mtls else None)
    return cfg, [*robots, *sups, *obs, *locs]


def cmd_acl(args) -> int:
    import sys

    if args.mtls and (args.password_dir or args.make_credentials):
        raise ConfigError("--password-dir" if args.password_dir else "--make-credentials",
                          args.password_dir or True, "only with --credentials (mTLS has no passwords)")
    cfg, identities = build(args)
    text = render(cfg, command_line(args))
    if not args.mtls:
        ensure_credentials(Path(args.credentials), identities, args.make_credentials, args.password_dir,
                           lambda m: print(m, file=sys.stderr))
    if args.out == "-":
        sys.stdout.write(text)
    else:
        try:
            Path(args.out).write_text(text)
        except OSError as exc:
            raise ConfigError("--out", args.out, f"cannot write ({exc.strerror})") from None
        print(f"swarm acl: wrote {args.out} ({len(identities)} identities)", file=sys.stderr)
    return 0
