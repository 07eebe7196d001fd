"""Agent processes for the simulator: swarmd agents with generated configs, one or several per
process.

With one agent per process each is `python -m swarmd.cli.agent_main --config rNN.toml` (the same
program systemd runs on a robot laptop); with M per process, `python -m sim.agent_host --config
... --config ...` runs M unchanged agents (each its own identity, session and token) in one
interpreter. Either way they are Zenoh clients of the sim server's router, and they die with
their launcher (Linux PR_SET_PDEATHSIG), so a SIGKILLed launcher leaves no orphans. A killed host
takes its agents down together.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from swarmd.errors import ConfigError


def agents_per_process(n_robots: int, requested: int | str | None = "auto") -> int:
    """How many agents share a process: `requested`, or automatically enough processes to keep
    every core busy (two per core, so that one waiting on the bus leaves the core to another) and
    no more (each interpreter costs ~60 MB and a start-up)."""
    if requested in (None, "auto"):
        procs = 2 * (os.cpu_count() or 1)
        return max(1, math.ceil(n_robots / procs))
    if isinstance(requested, bool) or not isinstance(requested, int) or requested < 1:
        raise ConfigError("--agents-per-process", requested, "must be an integer >= 1 (or auto)")
    return requested


def die_with_parent() -> None:
    """In the agent child: get SIGTERM when the launcher dies, even by SIGKILL (Linux prctl)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG = 1
    except OSError:
        pass


def agent_config(robot_id: str, swarm_id: str, endpoint: str, law: str, control: dict,
                 driver: dict | None = None, agent: dict | None = None) -> dict:
    """The TOML table of one simulated agent: the lockstep sim driver, a client of the router."""
    return {
        "robot_id": robot_id,
        "swarm_id": swarm_id,
        "driver": driver or {"kind": "sim"},
        "law": {"name": law},
        "control": dict(control),
        "zenoh": {"mode": "client", "connect": [endpoint], "gossip": False},
        "agent": {"autostart": True, "watchdog": False, **(agent or {})},
    }


class AgentProcesses:
    """The agent processes of one simulated swarm, their configs and logs in `directory`."""

    def __init__(self, directory: Path, log_level: str = "WARNING"):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.log_level = log_level
        self.procs: dict[str, subprocess.Popen] = {}  # robot id -> the process its agent runs in
        self._logs: dict[str, Path] = {}

    def spawn(self, robot_id: str, config: dict) -> None:
        """One agent, one process: the swarmd daemon itself."""
        self.spawn_group({robot_id: config})

    def spawn_group(self, configs: dict[str, dict]) -> None:
        """Agents sharing one process (sim/agent_host.py when more than one)."""
        from sim.emulators import toml_text

        paths = []
        for rid, config in configs.items():
            path = self.directory / f"{rid}.toml"
            path.write_text(toml_text(config))
            paths.append(str(path))
        ids = list(configs)
        name = ids[0] if len(ids) == 1 else f"{ids[0]}-{ids[-1]}"
        logf = open(self.directory / f"{name}.log", "ab")
        if len(ids) == 1:
            cmd = [sys.executable, "-m", "swarmd.cli.agent_main", "--config", paths[0], "--log-level", self.log_level]
        else:
            cmd = [sys.executable, "-m", "sim.agent_host", "--log-level", self.log_level]
            for path in paths:
                cmd += ["--config", path]
        proc = subprocess.Popen(cmd, stdout=logf, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                preexec_fn=die_with_parent)
        logf.close()
        for rid in ids:
            self.procs[rid] = proc
            self._logs[rid] = self.directory / f"{name}.log"

    def running(self) -> bool:
        """True while any agent process is alive."""
        return any(p.poll() is None for p in self.processes())

    def processes(self) -> list[subprocess.Popen]:
        """Each process once (several agents may share one)."""
        return list({id(p): p for p in self.procs.values()}.values())

    def alive(self, robot_id: str) -> bool:
        p = self.procs.get(robot_id)
        return p is not None and p.poll() is None

    def kill(self, robot_id: str, sig: int = signal.SIGKILL) -> None:
        self.procs[robot_id].send_signal(sig)

    def tail(self, robot_id: str) -> str:
        try:
            path = self._logs.get(robot_id, self.directory / f"{robot_id}.log")
            return path.read_text(errors="replace").strip().splitlines()[-1][-300:]
        except (OSError, IndexError):
            return "(no log)"

    def close(self, timeout_s: float = 10.0) -> None:
        """SIGTERM every agent (their wheels stop first), then SIGKILL what is left."""
        for p in self.processes():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for p in self.processes():
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.procs = {}
