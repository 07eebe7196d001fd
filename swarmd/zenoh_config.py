"""Zenoh session settings (validated) and their translation into a zenoh.Config.

One place builds every Zenoh config the project opens: the agents, the sim server, the supervisor,
`swarm router` and the tests. Settings come from the `[zenoh]` table of a robot or tool config; a
`config_file` (JSON5, e.g. one of deploy/zenoh/*.json5) is loaded first and the explicit fields are
applied on top. Secrets (passwords, private keys) are read from files and never logged.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from swarmd.errors import ConfigError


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
    try:
        text = Path(path).read_text().splitlines()
    except OSError as exc:
        raise ConfigError(field, path, f"cannot read ({exc.strerror})") from None
    if not text or not text[0].strip():
        raise ConfigError(field, path, "file is empty")
    return text[0].strip()


def parser_message(exc: Exception) -> str:
    """The JSON5 parser's error without its excerpt of the file (the line shown could hold a password)."""
    kept = []
    for line in str(exc).splitlines():
        line = line.strip()
        if line.startswith("-->"):
            kept.append("at line:column " + line.removeprefix("-->").strip())
        elif line.startswith("= "):
            kept.append(re.sub(r" at /\S+:\d+\.?$", "", line.removeprefix("= ")))
    if not kept:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        kept = [re.sub(r" at /\S+:\d+\.?$", "", first)]
    # serde quotes offending values ('invalid type: string "..."'): never echo them
    return re.sub(r'(string|str) \\?"(?:[^"\\]|\\.)*\\?"', r"\1 <redacted>", "; ".join(kept))


def _json(v) -> str:
    return json.dumps(v)


def to_zenoh_config(settings: ZenohSettings):
    """Build a zenoh.Config from validated settings."""
    import zenoh

    if settings.config_file:
        try:
            cfg = zenoh.Config.from_file(settings.config_file)
        except Exception as exc:  # zenoh raises ZError with the parser's message
            raise ConfigError("zenoh.config_file", settings.config_file,
                              f"not a valid Zenoh config: {parser_message(exc)}") from None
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
