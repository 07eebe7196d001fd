"""Load: 30 agents around one router for 10 minutes of wall time (a benchmark, not a test).

    python -m bench.load_30 [--agents 30] [--minutes 10] [--sample-s 30]

The sim server is the router; the agents are real swarmd processes on the lockstep sim driver.
Reports, every --sample-s: sim time, ticks/s, each agent's resident memory (mean / max / growth
since the first sample), and at the end: the wall-time distribution of a tick (a tick is one
control period of every agent: the loop's period under load), ticks that had to go on without
some agent's command (the server's overrun counter), and messages dropped by cause.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import threading
import time

from bench.lockstep import rss_mb


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agents", type=int, default=30)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--sample-s", type=float, default=30.0)
    args = ap.parse_args(argv)

    from sim.processes import SimSwarm
    from sim.trial import TrialSetup

    tick_wall: list[float] = []
    samples: list[dict] = []
    with SimSwarm(args.agents, {"wind": {"speed_mps": 1.0}}, seed=1) as swarm:
        last = [time.perf_counter()]
        t_end = time.monotonic() + 60 * args.minutes
        stop = threading.Event()

        def on_tick(world):
            now = time.perf_counter()
            tick_wall.append(now - last[0])
            last[0] = now

        def sampler():
            t0 = time.monotonic()
            while not stop.wait(args.sample_s):
                w = swarm.server.world
                rss = [rss_mb(p.pid) for p in swarm.procs.values() if p.poll() is None]
                samples.append({"wall_s": time.monotonic() - t0, "sim_s": w.t if w else 0.0, "ticks": len(tick_wall),
                                "rss_mean": statistics.mean(rss), "rss_max": max(rss)})
                s = samples[-1]
                print(f"  {s['wall_s']:6.0f} s wall  sim {s['sim_s']:7.1f} s  {s['ticks']} ticks  "
                      f"RSS/agent mean {s['rss_mean']:.1f} MB max {s['rss_max']:.1f} MB", flush=True)

        th = threading.Thread(target=sampler, daemon=True)
        th.start()
        # a fixed sim duration long enough to outlast the wall budget is cut by the sampler's clock
        setup = TrialSetup(seed=1, seconds=1e9, record_trajectory=False)

        def progress(world):
            on_tick(world)
            if time.monotonic() > t_end:
                raise _Done()

        try:
            swarm.run_trial(setup, progress=progress)
        except _Done:
            pass
        stop.set()
        drops = dict(swarm.server.drops.snapshot())
        for st in swarm.server.status.values():
            for k, v in st["drops"].items():
                drops[k] = drops.get(k, 0) + v
        late = swarm.server.late_ticks
        lost = list(swarm.server.lost)
    tw = sorted(tick_wall[10:])
    q = lambda f: 1000 * tw[min(len(tw) - 1, int(f * len(tw)))]  # noqa: E731
    print(f"agents {args.agents}, {len(tick_wall)} ticks in {args.minutes:.0f} min: {len(tick_wall) / (60 * args.minutes):.1f} ticks/s")
    print(f"tick wall time: median {q(0.5):.1f} ms, p99 {q(0.99):.1f} ms, max {1000 * tw[-1]:.1f} ms")
    print(f"ticks that went on without an agent's command (overruns): {late}; agents lost: {len(lost)}")
    if samples:
        growth = samples[-1]["rss_mean"] - samples[0]["rss_mean"]
        print(f"RSS/agent: first sample {samples[0]['rss_mean']:.1f} MB, last {samples[-1]['rss_mean']:.1f} MB "
              f"(growth {growth:+.1f} MB), max {max(s['rss_max'] for s in samples):.1f} MB")
    print(f"messages dropped: {sum(drops.values())} {drops}")
    return 0


class _Done(Exception):
    pass


if __name__ == "__main__":
    sys.exit(main())
