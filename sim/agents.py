"""Agent processes for the simulator: one `swarmd` daemon per robot, with a generated config.

Each agent is `python -m swarmd.cli.agent_main --config rNN.toml` (the same program systemd runs
on a robot laptop), a Zenoh client of the sim server's router. Agents die with their launcher
(Linux PR_SET_PDEATHSIG), so a SIGKILLed launcher leaves no orphans.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path


def die_with_parent() -> None:
    """In the agent child: get SIGTERM when the launcher dies, even by SIGKILL (Linux prctl)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG = 1
    except OSError:
        pass


def agent_config(robot_id: str, swarm_id: str, endpoint: str, law: str, control: dict,
                 driver: dict | None = None) -> dict:
    """The TOML table of one simulated agent: the lockstep sim driver, a client of the router."""
    return {
        "robot_id": robot_id,
        "swarm_id": swarm_id,
        "driver": driver or {"kind": "sim"},
        "law": {"name": law},
        "control": dict(control),
        "zenoh": {"mode": "client", "connect": [endpoint], "gossip": False},
        "agent": {"autostart": True, "watchdog": False},
    }


class AgentProcesses:
    """The agent processes of one simulated swarm, their configs and logs in `directory`."""

    def __init__(self, directory: Path, log_level: str = "WARNING"):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.log_level = log_level
        self.procs: dict[str, subprocess.Popen] = {}

    def spawn(self, robot_id: str, config: dict) -> None:
        from sim.emulators import toml_text

        cfg_path = self.directory / f"{robot_id}.toml"
        cfg_path.write_text(toml_text(config))
        logf = open(self.directory / f"{robot_id}.log", "ab")
        self.procs[robot_id] = subprocess.Popen(
            [sys.executable, "-m", "swarmd.cli.agent_main", "--config", str(cfg_path), "--log-level", self.log_level],
            stdout=logf, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, preexec_fn=die_with_parent,
        )
        logf.close()

    def running(self) -> bool:
        """True while any agent process is alive."""
        return any(p.poll() is None for p in self.procs.values())

    def alive(self, robot_id: str) -> bool:
        p = self.procs.get(robot_id)
        return p is not None and p.poll() is None

    def kill(self, robot_id: str, sig: int = signal.SIGKILL) -> None:
        self.procs[robot_id].send_signal(sig)

    def tail(self, robot_id: str) -> str:
        try:
            return (self.directory / f"{robot_id}.log").read_text(errors="replace").strip().splitlines()[-1][-300:]
        except (OSError, IndexError):
            return "(no log)"

    def close(self, timeout_s: float = 10.0) -> None:
        """SIGTERM every agent (their wheels stop first), then SIGKILL what is left."""
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for p in self.procs.values():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.procs = {}
