"""Zenoh session settings (validated) and their translation into a zenoh.Config.

One place builds every Zenoh config the project opens: the agents, the sim server, the supervisor,
`swarm router` and the tests. Settings come from the `[zenoh]` table of a robot or tool config; a
`config_file` (JSON5, e.g. one of deploy/zenoh/*.json5) is loaded first and the explicit fields are
applied on top. Secrets (passwords, private keys) are read from files and never logged.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from swarmd.errors import ConfigError
from swarmd.files import KIB, MIB, decode_text, read_bytes, read_text

#: a Zenoh JSON5 config with its access-control lists is a few KiB (deploy/zenoh/*.json5)
CONFIG_FILE_LIMIT = 1 * MIB
#: a password file holds one line
PASSWORD_FILE_LIMIT = 4 * KIB
#: a credentials dictionary (user:password per line) for a few thousand robots
CREDENTIALS_FILE_LIMIT = 1 * MIB
#: a PEM certificate chain or key (a P-256 key is 241 bytes, a certificate about 700)
PEM_FILE_LIMIT = 1 * MIB
#: the config file formats zenoh.Config.from_file reads, by suffix
CONFIG_SUFFIXES = (".json5", ".json", ".yaml", ".yml")


class TlsSettings(BaseModel):
    model_config = ConfigDict(extra="forbid")
    root_ca_certificate: str | None = None  # path to the CA (PEM)
    certificate: str | None = None  # this side's certificate (PEM)
    private_key: str | None = None  # this side's key (PEM); never logged
    enable_mtls: bool = False


class ZenohSettings(BaseModel):
    """The `[zenoh]` table of a config."""

    model_config = ConfigDict(extra="forbid")

    mode: Literal["peer", "client", "router"] = "peer"
    connect: list[str] = Field(default_factory=list)  # e.g. ["tcp/10.0.0.1:7447"]
    listen: list[str] = Field(default_factory=list)  # e.g. ["tcp/0.0.0.0:7447"]
    # Multicast scouting: off unless an interface is named (never "every interface").
    multicast_interface: str | None = None
    gossip: bool = True
    # Link lease: with 2000 ms a lost robot's liveliness token goes within about 2 s (ZENOH.md §5).
    lease_ms: int = Field(default=2000, ge=200, le=60000)
    keep_alive: int = Field(default=4, ge=1, le=32)
    user: str | None = None
    password_file: str | None = None  # file holding the password on its first line
    tls: TlsSettings | None = None
    config_file: str | None = None  # a JSON5 Zenoh config applied first

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints(cls, v: list[str]) -> list[str]:
        for ep in v:
            proto, sep, rest = ep.partition("/")
            if not sep or proto not in ("tcp", "udp", "tls", "quic", "unixsock-stream", "ws") or not rest:
                raise ValueError(f"endpoint {ep!r} is not <proto>/<address> (e.g. tcp/127.0.0.1:7447)")
        return v

    def redacted(self) -> dict:
        """A loggable view: the password itself is never read here, key paths are shown."""
        d = self.model_dump()
        if d.get("password_file"):
            d["password_file"] = "<set>"
        return d


def _read_secret(path: str, field: str) -> str:
    """The password on the first line of a password file (never echoed, whatever goes wrong)."""
    lines = read_text(path, field, PASSWORD_FILE_LIMIT).splitlines()
    if not lines or not lines[0].strip():
        raise ConfigError(field, path, "file is empty (the password goes on its first line)")
    return lines[0].strip()


# ---------------------------------------------------------------------------- parser errors
# Zenoh's parsers quote the file in their errors: pest shows the offending line, serde quotes
# the offending value ('invalid type: integer `1234`'), an unknown key ('unknown field `...`'),
# an endpoint or an id. Any of them can be a password. So the message is rebuilt from a fixed
# vocabulary: the position, the kind of error, and what the schema expected (serde's own tail,
# checked against a strict grammar of schema names). Nothing else of the original is kept.

_KINDS = (
    ("invalid type", "invalid type"),
    ("invalid value", "invalid value"),
    ("invalid length", "invalid length"),
    ("unknown field", "unknown field"),
    ("unknown variant", "unknown value"),
    ("duplicate field", "duplicate field"),
    ("missing field", "missing field"),
    ("error parsing number", "not a number"),
    ("Endpoints must be of the form", "invalid endpoint (must be <protocol>/<address>)"),
    ("Invalid id", "invalid Zenoh id (hexadecimal)"),
    ("Invalid Key Expr", "invalid key expression"),
    ("trailing characters", "trailing characters"),
    ("EOF while parsing", "unexpected end of file"),
)
#: what serde says it expected: "a string", "u64", "one of `a`, `b`", "`allow` or `deny`"
_NAME = r"`[A-Za-z0-9_]+`"
_EXPECTED = re.compile(
    rf"^(?:(?:a |an )?[A-Za-z0-9_ ]{{1,60}}|one of {_NAME}(?:, {_NAME})*|{_NAME}(?: or {_NAME})?)$"
)
#: pest's "= expected array, boolean, null, number, object, or string" (grammar rule names only)
_PEST = re.compile(r"^= ((?:un)?expected [A-Za-z_]+(?:, [A-Za-z_]+)*(?:,? or [A-Za-z_]+)?)(?: at /\S+)?\.?$")
#: serde's names for the kind of value it found (never the value itself)
_TYPE = re.compile(r"invalid type: (boolean|integer|floating point|string|sequence|map|unit value|unit|null|"
                   r"char|byte array|Option value|newtype struct|enum)\b")
#: schema names that serde puts in duplicate/missing field messages
_FIELD_NAME = re.compile(r"^(duplicate|missing) field (`[a-z0-9_]+`)")


def _inner(text: str) -> str:
    """serde's message without zenoh's wrapper (JSON error: Message { msg: "...", location... })."""
    m = re.search(r'msg: "(.*)", location:', text, re.S) or re.search(r'Error\("(.*)", line: \d+', text, re.S)
    return m.group(1) if m else text


def parser_message(exc: Exception) -> str:
    """A Zenoh config parser error as one line that holds nothing of the file's content.

    It names the position (line and column) when the parser gives one, the kind of error, and
    what the schema expected there; never the offending text (it could be a password).
    """
    text = str(exc)
    where = ""
    m = re.search(r"-->\s*(\d+):(\d+)", text) or re.search(r"line:? (\d+), column:? (\d+)", text)
    if m:
        where = f" at line {int(m.group(1))}, column {int(m.group(2))}"
    if re.search(r"^\s*-->", text, re.M):  # pest: a JSON5 syntax error
        what = "syntax error"
        for line in text.splitlines():
            pm = _PEST.match(line.strip())
            if pm:
                what += f" ({pm.group(1)})"
                break
        return what + where
    msg = _inner(text)
    what = "not accepted by Zenoh (the message is withheld: it would quote the file)"
    for key, label in _KINDS:
        if key in msg:
            what = label
            km = _TYPE.search(msg)
            if key == "invalid type" and km:
                what = f"invalid type ({km.group(1)})"
            fm = _FIELD_NAME.search(msg)
            if key in ("duplicate field", "missing field") and fm:
                what = f"{fm.group(1)} field {fm.group(2)}"
            elif ", expected " in msg:
                tail = msg.rsplit(", expected ", 1)[1].strip()
                tail = re.sub(r" at /\S+:\d+\.?$", "", tail)
                if _EXPECTED.match(tail):
                    what += f", expected {tail}"
            break
    return what + where


def open_message(exc: Exception) -> str:
    """zenoh.open's error without anything it quotes (a rule id, a key expression, a user name
    from the config) and without the Rust source locations; addresses and OS errors stay."""
    text = " ".join(str(exc).split())
    text = re.sub(r" at /\S+\.rs:\d+\.?", "", text)
    text = re.sub(r"'[^']*'|\"[^\"]*\"|`[^`]*`", "<...>", text)
    return text.strip() or type(exc).__name__


def load_config_file(path: str, field: str = "zenoh.config_file"):
    """A zenoh.Config from a JSON5 (or JSON, YAML) file: read with a size limit, checked, and never
    quoted in an error.

    The bytes read (and checked) are handed to zenoh's own parser through an in-memory file, so
    zenoh parses exactly what was checked, and gives line and column in its errors; nothing of
    the file touches the disk again.
    """
    import zenoh

    suffix = Path(path).suffix.lower()
    if suffix not in CONFIG_SUFFIXES:
        raise ConfigError(field, path, f"a Zenoh config is a {', '.join(CONFIG_SUFFIXES)} file")
    data = read_bytes(path, field, CONFIG_FILE_LIMIT)
    decode_text(data, path, field)
    fd = os.memfd_create("swarmd-zenoh-config", os.MFD_CLOEXEC)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
        with tempfile.TemporaryDirectory(prefix="swarmd-zenoh-") as tmp:
            link = Path(tmp) / f"config{suffix}"
            link.symlink_to(f"/proc/{os.getpid()}/fd/{fd}")
            try:
                return zenoh.Config.from_file(str(link))
            except Exception as exc:  # zenoh raises ZError with the parser's message
                raise ConfigError(field, path, f"not a valid Zenoh config: {parser_message(exc)}") from None
    finally:
        os.close(fd)


# ---------------------------------------------------------------------------- files a config names
#: paths inside a Zenoh config that name files zenoh reads when the session opens, and their kind
CONFIG_FILE_KEYS = (
    ("transport/auth/usrpwd/dictionary_file", "credentials"),
    ("transport/auth/pubkey/public_key_file", "pem"),
    ("transport/auth/pubkey/private_key_file", "key"),
    ("transport/auth/pubkey/known_keys_file", "text"),
    ("transport/link/tls/root_ca_certificate", "pem"),
    ("transport/link/tls/listen_certificate", "pem"),
    ("transport/link/tls/listen_private_key", "key"),
    ("transport/link/tls/connect_certificate", "pem"),
    ("transport/link/tls/connect_private_key", "key"),
)


def named_files(settings: "ZenohSettings", field: str = "zenoh",
                config_field: str | None = None) -> list[tuple[str, str, str]]:
    """Every file these settings make zenoh (or us) read, as (field, path, kind); the config
    file itself comes first. kind: "config", "password", "credentials", "pem", "key", "text".
    `config_field` names the config file in errors (default `<field>.config_file`; `swarm router`
    says --config)."""
    out: list[tuple[str, str, str]] = []
    if settings.config_file:
        cfield = config_field or f"{field}.config_file"
        out.append((cfield, settings.config_file, "config"))
        cfg = load_config_file(settings.config_file, cfield)
        for key, kind in CONFIG_FILE_KEYS:
            try:
                value = json.loads(cfg.get_json(key))
            except Exception:
                value = None
            if isinstance(value, str) and value:
                out.append((f"{cfield} ({key})", value, kind))
    if settings.password_file:
        out.append((f"{field}.password_file", settings.password_file, "password"))
    if settings.tls:
        for name, kind in (("root_ca_certificate", "pem"), ("certificate", "pem"), ("private_key", "key")):
            value = getattr(settings.tls, name)
            if value:
                out.append((f"{field}.tls.{name}", value, kind))
    return out


def check_named_file(field: str, path: str, kind: str) -> None:
    """Read one file a Zenoh setting names (bounded) and check its form; errors never quote it."""
    if kind == "config":
        load_config_file(path, field)
    elif kind == "password":
        _read_secret(path, field)
    elif kind == "credentials":
        text = read_text(path, field, CREDENTIALS_FILE_LIMIT)
        users = 0
        for n, line in enumerate(text.split("\n"), 1):
            if not line.strip():
                continue
            user, sep, password = line.partition(":")
            if not sep or not user.strip() or not password.strip():
                raise ConfigError(field, path, f"line {n} is not user:password (the line is not shown)")
            users += 1
        if not users:
            raise ConfigError(field, path, "holds no user:password line: every session would be refused")
    elif kind in ("pem", "key"):
        text = read_text(path, field, PEM_FILE_LIMIT)
        if "-----BEGIN " not in text:
            raise ConfigError(field, path, "is not a PEM file (no -----BEGIN line)")
        if kind == "key" and not re.search(r"-----BEGIN [A-Z ]*PRIVATE KEY-----", text):
            raise ConfigError(field, path, "holds no PEM private key")
        if kind == "pem" and "-----BEGIN CERTIFICATE-----" not in text and "PUBLIC KEY-----" not in text:
            raise ConfigError(field, path, "holds no PEM certificate")
    else:
        read_text(path, field, CREDENTIALS_FILE_LIMIT)


def check_files(settings: "ZenohSettings", field: str = "zenoh",
                config_field: str | None = None) -> list[tuple[str, str, str]]:
    """Check every file the settings name (swarmd --check, swarm router); returns them as
    named_files does."""
    files = named_files(settings, field, config_field)
    for f, path, kind in files:
        check_named_file(f, path, kind)
    return files


def _json(v) -> str:
    return json.dumps(v)


def to_zenoh_config(settings: ZenohSettings):
    """Build a zenoh.Config from validated settings."""
    import zenoh

    if settings.config_file:
        cfg = load_config_file(settings.config_file)
    else:
        cfg = zenoh.Config()
    # Over a config file, only the fields the user set explicitly win (a default must not
    # silently turn a file's client into a peer or undo its lease).
    explicit = settings.model_fields_set if settings.config_file else set(ZenohSettings.model_fields)
    if "mode" in explicit:
        cfg.insert_json5("mode", _json(settings.mode))
    if settings.connect:
        cfg.insert_json5("connect/endpoints", _json(settings.connect))
    if settings.listen:
        cfg.insert_json5("listen/endpoints", _json(settings.listen))
    if settings.multicast_interface:
        cfg.insert_json5("scouting/multicast/enabled", "true")
        cfg.insert_json5("scouting/multicast/interface", _json(settings.multicast_interface))
    elif not settings.config_file:
        cfg.insert_json5("scouting/multicast/enabled", "false")
    if not settings.gossip and "gossip" in explicit:
        cfg.insert_json5("scouting/gossip/enabled", "false")
    if "lease_ms" in explicit:
        cfg.insert_json5("transport/link/tx/lease", str(settings.lease_ms))
    if "keep_alive" in explicit:
        cfg.insert_json5("transport/link/tx/keep_alive", str(settings.keep_alive))
    if settings.user:
        if not settings.password_file:
            raise ConfigError("zenoh.password_file", None, "required when zenoh.user is set")
        password = _read_secret(settings.password_file, "zenoh.password_file")
        cfg.insert_json5(
            "transport/auth/usrpwd", _json({"user": settings.user, "password": password})
        )
    if settings.tls:
        t = settings.tls
        tls: dict = {}
        if t.root_ca_certificate:
            tls["root_ca_certificate"] = t.root_ca_certificate
        if t.enable_mtls:
            tls["enable_mtls"] = True
        if t.certificate and t.private_key:
            if settings.mode == "client" or settings.connect:
                tls["connect_certificate"] = t.certificate
                tls["connect_private_key"] = t.private_key
            if settings.mode == "router" or settings.listen:
                tls["listen_certificate"] = t.certificate
                tls["listen_private_key"] = t.private_key
        if tls:
            cfg.insert_json5("transport/link/tls", _json(tls))
    return cfg


def loopback_settings(mode: str = "peer", connect=(), listen=()) -> ZenohSettings:
    """Settings for sessions on one machine: explicit endpoints, no multicast scouting."""
    return ZenohSettings(mode=mode, connect=list(connect), listen=list(listen), gossip=False)


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
