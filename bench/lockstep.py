"""Lockstep speed: ticks per second with 10 and 30 agents, beside the raw Zenoh round trip.

    python -m bench.lockstep [--agents 10 30] [--seconds 60] [--pings 2000]

In one run: (1) the round-trip time of a raw Zenoh message between this process (the router) and
a client process (the floor: a tick needs about three hops: obs, state via the router, cmd);
(2) for each swarm size, a SimSwarm run of `--seconds` of sim time: ticks/s, the real-time factor
at 10 Hz control, and each agent's resident memory (VmRSS) at the end.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import textwrap
import time
from pathlib import Path

ECHO = textwrap.dedent(
    """
    import os, sys, zenoh
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", '["%s"]')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    s = zenoh.open(cfg)
    pub = s.declare_publisher("bench/pong", express=True)
    sub = s.declare_subscriber("bench/ping", lambda smp: pub.put(smp.payload.to_bytes()))
    tok = s.liveliness().declare_token("bench/echo")
    sys.stdin.read()
    s.close()
    os._exit(0)
    """
)


def zenoh_rtt(pings: int) -> dict:
    import threading

    from swarmd.bus import open_session
    from swarmd.zenoh_config import ZenohSettings, free_tcp_port

    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    s = open_session(ZenohSettings(mode="router", listen=[ep], gossip=False))
    got = threading.Event()
    sub = s.declare_subscriber("bench/pong", lambda smp: got.set())
    up = threading.Event()
    live = s.liveliness().declare_subscriber("bench/echo", lambda smp: up.set(), history=True)
    proc = subprocess.Popen([sys.executable, "-c", ECHO % ep], stdin=subprocess.PIPE)
    try:
        if not up.wait(30):
            raise RuntimeError("echo process did not come up")
        pub = s.declare_publisher("bench/ping", express=True)
        payload = b"x" * 160  # about a state message
        rtts = []
        for i in range(pings + 200):
            got.clear()
            t0 = time.perf_counter()
            pub.put(payload)
            if not got.wait(2.0):
                continue
            if i >= 200:
                rtts.append(time.perf_counter() - t0)
        rtts.sort()
        return {"median_us": 1e6 * statistics.median(rtts), "p90_us": 1e6 * rtts[int(0.9 * len(rtts))],
                "n": len(rtts)}
    finally:
        proc.stdin.close()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        sub.undeclare()
        live.undeclare()
        s.close()


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def swarm_speed(n: int, seconds: float) -> dict:
    from sim.processes import SimSwarm
    from sim.trial import TrialSetup

    t0 = time.monotonic()
    with SimSwarm(n, {"wind": {"speed_mps": 5.0}}, seed=1) as swarm:
        start_s = time.monotonic() - t0
        out = swarm.run_trial(TrialSetup(seed=1, seconds=seconds, record_trajectory=False))
        rss = [rss_mb(p.pid) for p in swarm.procs.values()]
    ticks_per_s = out["ticks"] / out["wall_seconds"]
    return {"agents": n, "start_s": start_s, "ticks": out["ticks"], "wall_s": out["wall_seconds"],
            "ticks_per_s": ticks_per_s, "tick_ms": 1000.0 / ticks_per_s, "realtime_factor_10hz": ticks_per_s / 10.0,
            "rss_mb_mean": statistics.mean(rss), "rss_mb_max": max(rss), "late_ticks": out["late_ticks"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agents", type=int, nargs="+", default=[10, 30])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--pings", type=int, default=2000)
    args = ap.parse_args(argv)
    rtt = zenoh_rtt(args.pings)
    print(f"raw Zenoh round trip (router <-> client process): median {rtt['median_us']:.0f} us, "
          f"p90 {rtt['p90_us']:.0f} us ({rtt['n']} pings)")
    print("| agents | start (s) | ticks/s | ms/tick | tick / RTT | real-time factor at 10 Hz | RSS/agent (MB) |")
    print("|---|---|---|---|---|---|---|")
    for n in args.agents:
        r = swarm_speed(n, args.seconds)
        print(f"| {n} | {r['start_s']:.1f} | {r['ticks_per_s']:.1f} | {r['tick_ms']:.1f} | "
              f"{1000 * r['tick_ms'] / rtt['median_us']:.0f}x | {r['realtime_factor_10hz']:.1f} | "
              f"{r['rss_mb_mean']:.1f} (max {r['rss_mb_max']:.1f}) |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
