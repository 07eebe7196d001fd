"""`swarm certs` never writes a key (or a certificate) through a symlink or into a file it did not
create: real `swarm certs` subprocesses and real openssl, with dangling and live symlinks planted
where the outputs go, and a permissive umask."""

from __future__ import annotations

import os
import stat
import subprocess

import pytest

from deploy_helpers import certs_command


def _certs(*args, umask: int | None = None):
    def preexec():
        if umask is not None:
            os.umask(umask)

    return subprocess.run(certs_command() + list(args), capture_output=True, text=True, timeout=60,
                          preexec_fn=preexec)


@pytest.fixture
def ca_dir(tmp_path):
    d = tmp_path / "tls"
    proc = _certs("ca", "--dir", str(d))
    assert proc.returncode == 0, proc.stderr
    return d


@pytest.mark.parametrize("name", ["robot01.key", "robot01.pem"])
def test_dangling_symlink_is_refused_and_its_target_never_created(tmp_path, ca_dir, name):
    target = tmp_path / "elsewhere" / "stolen"
    target.parent.mkdir()
    (ca_dir / name).symlink_to(target)
    proc = _certs("issue", "robot01", "--dir", str(ca_dir))
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"swarm certs: error: --dir='{ca_dir}': would overwrite {ca_dir / name} (use --force)"]
    assert not target.exists()
    # --force replaces the link itself: the target is still never created
    proc = _certs("issue", "robot01", "--dir", str(ca_dir), "--force")
    assert proc.returncode == 0, proc.stderr
    assert not target.exists() and not (ca_dir / name).is_symlink()
    key = ca_dir / "robot01.key"
    assert stat.S_IMODE(key.stat().st_mode) == 0o600 and "PRIVATE KEY" in key.read_text()


def test_symlink_to_an_existing_file_leaves_that_file_alone(tmp_path, ca_dir):
    victim = tmp_path / "authorized_keys"
    victim.write_text("precious\n")
    os.chmod(victim, 0o644)
    (ca_dir / "robot01.key").symlink_to(victim)
    assert _certs("issue", "robot01", "--dir", str(ca_dir)).returncode == 2
    assert _certs("issue", "robot01", "--dir", str(ca_dir), "--force").returncode == 0
    assert victim.read_text() == "precious\n" and stat.S_IMODE(victim.stat().st_mode) == 0o644
    assert not (ca_dir / "robot01.key").is_symlink()


def test_ca_key_through_a_dangling_symlink(tmp_path):
    d = tmp_path / "tls"
    d.mkdir()
    target = tmp_path / "ca-key-copy"
    (d / "ca.key").symlink_to(target)
    proc = _certs("ca", "--dir", str(d))
    assert proc.returncode == 2 and "would overwrite" in proc.stderr
    assert not target.exists()


def test_keys_are_0600_whatever_the_umask(tmp_path):
    d = tmp_path / "tls"
    assert _certs("ca", "--dir", str(d), umask=0).returncode == 0
    assert _certs("issue", "robot01", "supervisor", "--dir", str(d), umask=0).returncode == 0
    for name in ("ca.key", "robot01.key", "supervisor.key"):
        assert stat.S_IMODE((d / name).stat().st_mode) == 0o600, name
    for name in ("ca.pem", "robot01.pem", "supervisor.pem"):
        assert stat.S_IMODE((d / name).stat().st_mode) == 0o644, name
    assert not [p.name for p in d.iterdir() if p.name.startswith(".")]  # no temporary file left behind
