"""Swarms of real agents over real Zenoh, scoped subscriptions beside the all-states layout.

    python -m bench.scoped_scale                        # 10, 100 and 300 robots, both layouts
    python -m bench.scoped_scale --robots 100 --seconds 30 --kill

The processes engine (one sim server that is also the Zenoh router, agents as clients, several
agents per process: `agents_per_process` auto), 5 m/s wind (Delta_d = the cell side = 1 m), the
robots released along a cross-wind front 1 m deep at 0.5 m spacing (a deployed line: the density
of a swarm at work, where scoping matters). Per size and layout: start-up time, ticks per wall
second and the real-time factor at 10 Hz, the tick time over the raw Zenoh round trip, and what
the agents report with every command: states received per agent per tick and neighbours within
Delta_d per agent per tick (target: states at most twice the neighbours, flat in N). `--kill`
also SIGKILLs one host of 10 agents of a 100-robot swarm mid-run and reports how fast the
survivors dropped them (the liveliness lease is 2 s) and whether the run went on.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import statistics
import time


def world_for(n: int) -> tuple[dict, tuple]:
    length = max(4.0, 0.5 * n)
    height = length + 8.0
    world = {"arena": {"width_m": 30.0, "height_m": height}, "wind": {"speed_mps": 5.0},
             "plume": {"model": "gaussian", "source_xy": [3.0, height / 2]}}
    return world, (14.0, 15.0, 4.0, 4.0 + length)


def raw_rtt_us(samples: int = 300) -> float:
    """Median round trip between two client sessions through a Python router (this process)."""
    import threading

    import zenoh

    from swarmd.bus import open_session
    from swarmd.zenoh_config import ZenohSettings, free_tcp_port, loopback_settings, to_zenoh_config

    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_session(ZenohSettings(mode="router", listen=[ep], gossip=False))
    a = zenoh.open(to_zenoh_config(loopback_settings("client", connect=[ep])))
    b = zenoh.open(to_zenoh_config(loopback_settings("client", connect=[ep])))
    got = threading.Event()
    b.declare_subscriber("bench/ping", lambda s: b.put("bench/pong", s.payload.to_bytes()))
    a.declare_subscriber("bench/pong", lambda s: got.set())
    time.sleep(0.5)
    out = []
    for _ in range(samples):
        got.clear()
        t0 = time.perf_counter()
        a.put("bench/ping", b"x" * 160)
        if got.wait(1.0):
            out.append((time.perf_counter() - t0) * 1e6)
    for s in (a, b, router):
        s.close()
    return statistics.median(out) if out else float("nan")


def one_run(n: int, scoped: bool, seconds: float, kill: bool = False) -> dict:
    from sim.processes import SimSwarm
    from sim.trial import TrialSetup

    world, region = world_for(n)
    t0 = time.monotonic()
    info: dict = {}
    with SimSwarm(n, world, seed=1, scoped=scoped, agents_per_process="auto" if not kill else 10) as swarm:
        start_s = time.monotonic() - t0

        def progress(w):
            if kill and w.tick == 100 and "killed" not in info:
                info["killed"] = time.monotonic()
                swarm.procs["r20"].send_signal(signal.SIGKILL)
            if kill and "killed" in info and "dropped" not in info and len(swarm.server.lost) >= 10:
                info["dropped"] = time.monotonic()

        t1 = time.monotonic()
        out = swarm.run_trial(TrialSetup(seed=2, seconds=seconds, release_region=region, min_separation_m=0.45,
                                         record_trajectory=False), progress=progress)
        wall = time.monotonic() - t1
        procs = len(swarm.agents.processes())
    ticks_s = out["ticks"] / wall
    row = {"robots": n, "layout": "scoped" if scoped else "all-states", "agent_processes": procs,
           "start_s": round(start_s, 1), "ticks_per_s": round(ticks_s, 1), "realtime_x": round(ticks_s / 10.0, 2),
           "ms_per_tick": round(1000.0 / ticks_s, 1), "late_ticks": out["late_ticks"], "sim_s": out["sim_seconds"],
           "delivery": out["delivery"]}
    if kill:
        row["lost"] = len(out["lost_robots"])
        row["dropped_after_s"] = round(info["dropped"] - info["killed"], 3) if "dropped" in info else None
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", type=int, nargs="+", default=[10, 100, 300])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--layouts", nargs="+", default=["scoped", "all-states"], choices=["scoped", "all-states"])
    ap.add_argument("--kill", action="store_true", help="also kill one host of 10 agents of a 100-robot swarm")
    args = ap.parse_args(argv)
    rtt = raw_rtt_us()
    print(json.dumps({"raw_rtt_us_median": round(rtt, 1)}), flush=True)
    for n in args.robots:
        for layout in args.layouts:
            row = one_run(n, layout == "scoped", args.seconds)
            row["tick_over_rtt"] = round(row["ms_per_tick"] * 1000.0 / rtt)
            print(json.dumps(row), flush=True)
    if args.kill:
        print(json.dumps(one_run(100, True, args.seconds, kill=True)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
