"""A flood of forged messages on a running simulated swarm: memory and tick rate.

    python -m bench.flood [--rate 10000] [--seconds 20]

Three real agents around the sim server (the processes engine). A forger on the same router
publishes `--rate` messages a second for `--seconds`: states from ever-new robot ids in
the cell where the agents stand (their peer tables used to grow without end) and events on a member's key (the server's event log). Printed:
each agent's and the sim server's RSS before, at the end of the flood and after, and the tick
rate before, during and after (ticks per wall second, from the lockstep loop itself).
"""

from __future__ import annotations

import argparse
import json
import os
import threading
import time


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


class _Done(Exception):
    pass


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate", type=int, default=10_000, help="forged messages per second (default 10000)")
    ap.add_argument("--seconds", type=float, default=20.0, help="flood duration (default 20)")
    ap.add_argument("--quiet-s", type=float, default=8.0, help="measured before and after the flood (default 8)")
    args = ap.parse_args(argv)

    import zenoh

    from sim.processes import SimSwarm
    from sim.trial import TrialSetup
    from swarmd import keys
    from swarmd.messages import pack
    from swarmd.scope import cell_of
    from swarmd.zenoh_config import loopback_settings, to_zenoh_config

    phases = {"before": (0.0, args.quiet_s), "during": (args.quiet_s, args.quiet_s + args.seconds),
              "after": (args.quiet_s + args.seconds, 2 * args.quiet_s + args.seconds)}
    ticks: list[float] = []
    mem: dict[str, dict] = {}
    sent = {"n": 0}
    with SimSwarm(3, {"wind": {"speed_mps": 5.0}}, seed=1) as swarm:
        sid = swarm.swarm_id
        pids = {r: p.pid for r, p in swarm.procs.items()}
        t0 = time.monotonic()
        stop = threading.Event()

        def snapshot(name):
            mem[name] = {r: round(rss_mb(pid), 1) for r, pid in pids.items()}
            mem[name]["sim_server"] = round(rss_mb(os.getpid()), 1)

        def flood():
            start, end = t0 + phases["during"][0], t0 + phases["during"][1]
            while time.monotonic() < start:
                time.sleep(0.01)
            # the forged states go where the agents listen: the cell robot r00 stands in (scoped
            # subscriptions would filter states published anywhere else before they reach an agent)
            x, y, _ = swarm.server.world.poses()["r00"]
            cell = cell_of(x, y, swarm.cell_m)
            fx, fy = (cell[0] + 0.5) * swarm.cell_m, (cell[1] + 0.5) * swarm.cell_m
            with zenoh.open(to_zenoh_config(loopback_settings("client", connect=[swarm.endpoint]))) as s:
                n = 0
                batch = max(1, args.rate // 100)
                while time.monotonic() < end and not stop.is_set():
                    tb = time.monotonic()
                    for _ in range(batch):
                        n += 1
                        if n % 2:
                            rid = f"x{n}"
                            s.put(keys.state_in_cell(sid, rid, cell), pack("state", {"robot": rid, "seq": n, "tick": 0, "t": 0.0,
                                  "pose": [fx, fy, 0.0], "wind": [5.0, 0.0], "gas": 0.0, "detection": False}))
                        else:
                            s.put(keys.event(sid, "r01"), pack("event", {"robot": "r01", "t": 0.0,
                                                                         "kind": "detection", "detail": f"f{n}"}))
                    sent["n"] = n
                    time.sleep(max(0.0, 0.01 - (time.monotonic() - tb)))

        def progress(world):
            now = time.monotonic() - t0
            ticks.append(now)
            if "before" not in mem and now >= phases["before"][1] - 0.5:
                snapshot("before")
            if "during" not in mem and now >= phases["during"][1] - 0.5:
                snapshot("during")
            if now >= phases["after"][1]:
                snapshot("after")
                raise _Done

        th = threading.Thread(target=flood, daemon=True)
        th.start()
        try:
            swarm.run_trial(TrialSetup(seed=1, seconds=1e6, record_trajectory=False), progress=progress)
        except _Done:
            pass
        finally:
            stop.set()
            th.join(10)
        drops = swarm.server.drops.snapshot()
        agent_drops: dict = {}
        for st in swarm.server.status.values():
            for k, v in st["drops"].items():
                agent_drops[k] = agent_drops.get(k, 0) + v
    rate = {}
    for name, (a, b) in phases.items():
        n = sum(1 for t in ticks if a <= t < b)
        rate[name] = round(n / (b - a), 1)
    result = {"rate_msgs_per_s": args.rate, "flood_s": args.seconds,
              "sent": sent["n"], "achieved_msgs_per_s": round(sent["n"] / args.seconds),
              "rss_mb": mem, "ticks_per_s": rate, "server_drops": drops, "agent_drops": agent_drops}
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
