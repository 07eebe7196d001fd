"""`python -m sim.agent_host --config r00.toml --config r01.toml ...`: several swarmd agents in one
process, for simulation.

Each agent is the unchanged `swarmd.agent.Agent` the daemon runs under systemd, with its own
config, robot identity, Zenoh session (its own keys and liveliness token) and control-loop
thread; only the process (and its Python interpreter lock) is shared, which makes a large
simulated swarm cheap to start and to run (one interpreter per M robots instead of per robot).
A killed host takes all its agents down together, as if their robots had lost power at once:
their tokens go, and the sim server removes them from the world (docs/world.md).

SIGTERM or SIGINT stops every agent's wheels, then their loops, then closes them. The host dies
with its launcher (PR_SET_PDEATHSIG, set by sim/agents.py when it spawns the host). Exit status:
2 for a bad config (one line naming it), 1 if an agent's loop crashed, 0 otherwise.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.agent_host", description=__doc__.splitlines()[0])
    ap.add_argument("--config", action="append", required=True, help="an agent TOML file (repeat per agent)")
    ap.add_argument("--log-level", default="WARNING", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    args = ap.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")

    import drivers  # noqa: F401  (adds the driver kinds to the core's table)
    from swarmd.agent import Agent
    from swarmd.config import load_config
    from swarmd.errors import ConfigError, SwarmdError

    agents: list[Agent] = []
    try:
        configs = [load_config(path) for path in args.config]
        ids = [c.robot_id for c in configs]
        if len(set(ids)) != len(ids):
            raise ConfigError("--config", ids, "two configs name the same robot")
        for cfg in configs:
            agent = Agent(cfg)
            agent.start()
            agents.append(agent)
    except ConfigError as exc:
        print(f"agent_host: error: {exc}", file=sys.stderr)
        for a in agents:
            a.close()
        return 2
    except SwarmdError as exc:
        print(f"agent_host: error: {exc}", file=sys.stderr)
        for a in agents:
            a.close()
        return 1

    def on_signal(signum, _frame):
        for a in agents:
            a.driver.stop()  # wheels first, then leave the loops
        for a in agents:
            a.stopping.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    workers = [threading.Thread(target=a.run, name=f"swarmd-loop-{a.robot}", daemon=True) for a in agents]
    for w in workers:
        w.start()
    while any(w.is_alive() for w in workers):
        for w in workers:
            w.join(0.2)
    for a in agents:
        a.close()
    return 1 if any(a.crashed for a in agents) else 0


if __name__ == "__main__":
    sys.exit(main())
