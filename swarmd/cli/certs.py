"""`swarm certs`: a small certificate authority for Zenoh TLS and mutual TLS.

    swarm certs ca --dir /etc/swarmd/tls                      # ca.pem + ca.key (keep ca.key offline)
    swarm certs issue router --dir DIR --dns router.swarm.lan --ip 192.168.50.1
    swarm certs issue robot01 robot02 supervisor --dir DIR    # one key + certificate each

Every certificate's Common Name is its name, which is what a mutual-TLS access-control rule matches
(`cert_common_names` in deploy/zenoh/router-mtls.json5). Issued certificates carry both the server
and the client extended key usage, so the same one serves a router, a client or a TLS peer. Keys
are EC P-256 (PKCS#8 PEM), written with mode 0600 and never printed. Every output is made in a
private work directory and then put in place as a file this command creates (never through a
symlink, never into an existing file; with --force the old name is replaced, not written into).

The work is done by the `openssl` command-line tool (present on every Debian/Ubuntu robot laptop),
so the project needs no extra Python dependency; the equivalent openssl steps are in docs/deploy.md.
"""

from __future__ import annotations

import ipaddress
import os
import re
import secrets
import shutil
import subprocess
import tempfile
from contextlib import contextmanager
from pathlib import Path

from swarmd.errors import ConfigError, SwarmdError

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
_DNS = re.compile(r"^(?=.{1,253}$)([A-Za-z0-9_]([A-Za-z0-9_-]{0,61}[A-Za-z0-9_])?)(\.[A-Za-z0-9_]([A-Za-z0-9_-]{0,61}[A-Za-z0-9_])?)*$")

CA_CERT = "ca.pem"
CA_KEY = "ca.key"


class CertError(SwarmdError):
    """openssl failed (its own message is included; it never contains key material)."""


def _check_name(field: str, name: str) -> str:
    if not _NAME.match(name) or name in (Path(CA_CERT).stem,):
        raise ConfigError(field, name, "must be 1-64 characters of [A-Za-z0-9_.-], not starting with '.', and not 'ca'")
    return name


def _check_dns(name: str) -> str:
    if not _DNS.match(name):
        raise ConfigError("--dns", name, "not a valid DNS name")
    return name


def _check_ip(text: str) -> str:
    try:
        return str(ipaddress.ip_address(text))
    except ValueError:
        raise ConfigError("--ip", text, "not an IPv4 or IPv6 address") from None


def _check_days(days: int) -> int:
    if not 1 <= days <= 36500:
        raise ConfigError("--days", days, "must be between 1 and 36500")
    return days


def _openssl() -> str:
    path = shutil.which("openssl")
    if not path:
        raise CertError("the openssl command is not installed (apt-get install openssl)")
    return path


@contextmanager
def _private_umask():
    """Files openssl creates (keys) are readable by their owner only, from the first byte."""
    old = os.umask(0o077)
    try:
        yield
    finally:
        os.umask(old)


def _run(args: list[str]) -> None:
    proc = subprocess.run([_openssl(), *args], capture_output=True, text=True)
    if proc.returncode != 0:
        raise CertError(f"openssl {args[0]} failed: {proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode}")


def _extensions_file(workdir: Path, dns: list[str], ips: list[str]) -> Path:
    lines = [
        "[req]", "distinguished_name = dn", "prompt = no", "[dn]", "CN = unused",
        "[ca_ext]",
        "basicConstraints = critical, CA:TRUE, pathlen:0",
        "keyUsage = critical, keyCertSign, cRLSign",
        "subjectKeyIdentifier = hash",
        "[leaf_ext]",
        "basicConstraints = critical, CA:FALSE",
        "keyUsage = critical, digitalSignature",
        "extendedKeyUsage = serverAuth, clientAuth",
        "subjectKeyIdentifier = hash",
        "authorityKeyIdentifier = keyid, issuer",
        "subjectAltName = @alt",
        "[alt]",
    ]
    lines += [f"DNS.{i} = {d}" for i, d in enumerate(dns, 1)]
    lines += [f"IP.{i} = {a}" for i, a in enumerate(ips, 1)]
    path = workdir / "swarmd-openssl.cnf"
    path.write_text("\n".join(lines) + "\n")
    return path


def _new_key(path: Path) -> None:
    """A new P-256 key at `path`, inside the private work directory (never the destination)."""
    _run(["genpkey", "-algorithm", "EC", "-pkeyopt", "ec_paramgen_curve:P-256", "-out", str(path)])
    path.chmod(0o600)


def _refuse_overwrite(paths: list[Path], force: bool) -> None:
    """Refuse existing outputs without --force; a symlink (even a dangling one) counts as existing,
    and with --force it is replaced itself, never written through."""
    existing = [str(p) for p in paths if os.path.lexists(p)]
    if existing and not force:
        raise ConfigError("--dir", str(paths[0].parent), f"would overwrite {', '.join(existing)} (use --force)")
    for p in paths:
        if os.path.isdir(p) and not os.path.islink(p):
            raise ConfigError("--dir", str(p.parent), f"{p} is a directory")


def _install(made: Path, dest: Path, mode: int, force: bool) -> None:
    """Put a file made in the private work directory at `dest` with exactly `mode`.

    Its bytes go into a new file that this call creates (O_CREAT | O_EXCL | O_NOFOLLOW, so never
    an existing file and never through a symlink), then that file takes the name `dest`: with
    os.link, which fails if anything (a file, a symlink, a dangling symlink) has the name, or
    with --force os.replace, which replaces the name itself, never a symlink's target."""
    data = made.read_bytes()
    tmp = dest.parent / f".{dest.name}.{secrets.token_hex(8)}.tmp"
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, mode)
    except OSError as exc:
        raise ConfigError("--dir", str(dest.parent), f"cannot create a file there ({exc.strerror})") from None
    try:
        try:
            os.fchmod(fd, mode)
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        if force:
            os.replace(tmp, dest)
        else:
            try:
                os.link(tmp, dest, follow_symlinks=False)
            except FileExistsError:
                raise ConfigError("--dir", str(dest.parent), f"would overwrite {dest} (use --force)") from None
    except OSError as exc:
        raise ConfigError("--dir", str(dest.parent), f"cannot write {dest.name} ({exc.strerror})") from None
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)


def make_ca(directory: Path, common_name: str = "swarmd CA", days: int = 3650, force: bool = False) -> tuple[Path, Path]:
    """Create a self-signed CA: (ca.pem, ca.key) in `directory`."""
    directory = Path(directory)
    _check_days(days)
    if not common_name or "/" in common_name or len(common_name) > 64:
        raise ConfigError("--name", common_name, "must be 1-64 characters without '/'")
    cert, key = directory / CA_CERT, directory / CA_KEY
    _refuse_overwrite([cert, key], force)
    directory.mkdir(parents=True, exist_ok=True)
    with _private_umask(), tempfile.TemporaryDirectory() as tmp:
        cnf = _extensions_file(Path(tmp), [], [])
        new_key, new_cert = Path(tmp) / CA_KEY, Path(tmp) / CA_CERT
        _new_key(new_key)
        _run(["req", "-x509", "-new", "-sha256", "-key", str(new_key), "-subj", f"/CN={common_name}",
              "-config", str(cnf), "-extensions", "ca_ext", "-days", str(days), "-out", str(new_cert)])
        _install(new_key, key, 0o600, force)
        _install(new_cert, cert, 0o644, force)
    return cert, key


def issue(directory: Path, name: str, dns: list[str] = (), ips: list[str] = (), days: int = 825,
          force: bool = False, ca_directory: Path | None = None) -> tuple[Path, Path]:
    """Issue `<name>.pem` + `<name>.key`, CN = name, signed by the CA in `ca_directory` (default: `directory`).

    The subject alternative names are the name itself plus `dns` and `ips` (a TLS client checks the
    router's address against these).
    """
    directory = Path(directory)
    ca_dir = Path(ca_directory) if ca_directory else directory
    _check_name("name", name)
    dns_names = [name] + [_check_dns(d) for d in dns if d != name]
    ip_list = [_check_ip(a) for a in ips]
    _check_days(days)
    ca_cert, ca_key = ca_dir / CA_CERT, ca_dir / CA_KEY
    for path in (ca_cert, ca_key):
        if not path.is_file():
            raise ConfigError("--ca-dir", str(ca_dir), f"no {path.name} there (run `swarm certs ca` first)")
    cert, key = directory / f"{name}.pem", directory / f"{name}.key"
    _refuse_overwrite([cert, key], force)
    directory.mkdir(parents=True, exist_ok=True)
    with _private_umask(), tempfile.TemporaryDirectory() as tmp:
        cnf = _extensions_file(Path(tmp), dns_names, ip_list)
        csr = Path(tmp) / "req.csr"
        new_key, new_cert = Path(tmp) / "leaf.key", Path(tmp) / "leaf.pem"
        _new_key(new_key)
        _run(["req", "-new", "-sha256", "-key", str(new_key), "-subj", f"/CN={name}", "-config", str(cnf),
              "-out", str(csr)])
        _run(["x509", "-req", "-sha256", "-in", str(csr), "-CA", str(ca_cert), "-CAkey", str(ca_key),
              "-set_serial", "0x" + secrets.token_hex(16), "-days", str(days),
              "-extfile", str(cnf), "-extensions", "leaf_ext", "-out", str(new_cert)])
        _install(new_key, key, 0o600, force)
        _install(new_cert, cert, 0o644, force)
    return cert, key


def _cmd_ca(args) -> int:
    cert, key = make_ca(Path(args.dir), args.name, args.days, args.force)
    print(f"CA certificate: {cert}")
    print(f"CA private key: {key} (mode 0600; keep it off the robots)")
    return 0


def _cmd_issue(args) -> int:
    for name in args.names:
        cert, key = issue(Path(args.dir), name, args.dns, args.ip, args.days, args.force,
                          Path(args.ca_dir) if args.ca_dir else None)
        print(f"{name}: certificate {cert}, private key {key} (mode 0600)")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("certs", help="make a CA and per-robot certificates for Zenoh TLS / mTLS")
    sub = p.add_subparsers(dest="certs_command", metavar="ACTION", required=True)

    ca = sub.add_parser("ca", help="create a self-signed certificate authority (ca.pem, ca.key)")
    ca.add_argument("--dir", required=True, help="output directory")
    ca.add_argument("--name", default="swarmd CA", help="the CA's common name")
    ca.add_argument("--days", type=int, default=3650)
    ca.add_argument("--force", action="store_true", help="overwrite an existing CA")
    ca.set_defaults(func=_cmd_ca)

    iss = sub.add_parser("issue", help="issue <name>.pem/<name>.key for robots, the supervisor or a router")
    iss.add_argument("names", nargs="+", help="robot ids, 'supervisor', 'router', ... (each becomes the CN)")
    iss.add_argument("--dir", required=True, help="output directory (and the CA's unless --ca-dir)")
    iss.add_argument("--ca-dir", help="directory holding ca.pem and ca.key")
    iss.add_argument("--dns", action="append", default=[], help="extra DNS name in the certificate (repeatable)")
    iss.add_argument("--ip", action="append", default=[], help="IP address in the certificate (repeatable)")
    iss.add_argument("--days", type=int, default=825)
    iss.add_argument("--force", action="store_true", help="overwrite existing files")
    iss.set_defaults(func=_cmd_issue)
