"""deploy/install.sh staged into a temp root (--root implies --no-system: no useradd, udevadm or
systemctl; --skip-venv: the virtualenv step needs the network or a wheelhouse, see docs/deploy.md)."""

from __future__ import annotations

import shutil
import stat
import subprocess

from deploy_helpers import REPO

SCRIPT = REPO / "deploy" / "install.sh"


def run(*args, check=True):
    proc = subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, timeout=60)
    if check:
        assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


def mode(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_script_is_valid_bash_and_executable():
    subprocess.run(["bash", "-n", str(SCRIPT)], check=True)
    assert SCRIPT.stat().st_mode & stat.S_IXUSR
    if shutil.which("shellcheck"):
        print("check: shellcheck")
        subprocess.run(["shellcheck", str(SCRIPT)], check=True)
    else:
        print("check: bash -n only (shellcheck not installed)")


def test_staged_install_layout(tmp_path):
    out = run("--root", str(tmp_path), "--skip-venv").stdout
    assert "wrote /etc/swarmd/robot.toml" in out
    etc = tmp_path / "etc" / "swarmd"
    assert (etc / "robot.toml").read_text() == (REPO / "deploy" / "robot.example.toml").read_text()
    assert mode(etc / "robot.toml") == 0o640
    assert mode(etc / "tls") == 0o750
    shipped = sorted(p.name for p in (REPO / "deploy" / "zenoh").glob("*.json5"))
    assert sorted(p.name for p in (etc / "zenoh").glob("*.json5")) == shipped
    assert (etc / "zenoh" / "credentials.example.txt").exists()
    assert not (etc / "zenoh" / "credentials.txt").exists()  # never a real secret
    assert (tmp_path / "etc/udev/rules.d/99-swarmd.rules").read_text() == (REPO / "deploy/udev/99-swarmd.rules").read_text()
    unit = tmp_path / "etc/systemd/system/swarmd.service"
    assert unit.read_text() == (REPO / "deploy/systemd/swarmd.service").read_text()
    assert not (tmp_path / "etc/systemd/system/swarm-router.service").exists()
    assert (tmp_path / "opt/swarmd/share/doc").is_dir()


def test_rerun_keeps_the_users_edits(tmp_path):
    run("--root", str(tmp_path), "--skip-venv")
    etc = tmp_path / "etc" / "swarmd"
    (etc / "robot.toml").write_text('robot_id = "robot07"\n')
    edited = etc / "zenoh" / "client.json5"
    edited.write_text('{mode: "client", connect: {endpoints: ["tcp/10.1.1.1:7447"]}}\n')
    out = run("--root", str(tmp_path), "--skip-venv").stdout
    assert "kept existing /etc/swarmd/robot.toml" in out
    assert (etc / "robot.toml").read_text() == 'robot_id = "robot07"\n'
    assert "10.1.1.1" in edited.read_text()
    assert (etc / "zenoh" / "client.json5.dist").read_text() == (REPO / "deploy/zenoh/client.json5").read_text()


def test_router_option_and_prefix(tmp_path):
    run("--root", str(tmp_path), "--skip-venv", "--router", "--prefix", "/srv/swarm")
    router = (tmp_path / "etc/systemd/system/swarm-router.service").read_text()
    assert "ExecStart=/srv/swarm/venv/bin/swarm router --config ${ROUTER_CONFIG}" in router
    agent = (tmp_path / "etc/systemd/system/swarmd.service").read_text()
    assert "ExecStart=/srv/swarm/venv/bin/swarmd --config /etc/swarmd/robot.toml" in agent
    assert "/opt/swarmd" not in agent


def test_bad_options_are_named(tmp_path):
    for args, needle in (
        (["--bogus"], "unknown option '--bogus'"),
        (["--root", str(tmp_path), "--prefix", "relative/dir"], "--prefix='relative/dir'"),
        (["--root", str(tmp_path), "--source", str(tmp_path)], f"--source='{tmp_path}'"),
        (["--root", str(tmp_path), "--wheelhouse", str(tmp_path / "none")], "--wheelhouse="),
        (["--root", str(tmp_path), "--python", "/nonexistent/python3"], "--python='/nonexistent/python3'"),
    ):
        proc = run(*args, check=False)
        assert proc.returncode != 0, args
        assert needle in proc.stderr, (needle, proc.stderr)


def test_help():
    out = run("--help").stdout
    assert "--wheelhouse DIR" in out and "set -euo" not in out
