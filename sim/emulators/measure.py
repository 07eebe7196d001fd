"""Latency figures of the hardware drivers against the emulators (a benchmark, not a test).

    python -m sim.emulators.measure [--repeats 20]

Measures, on real ptys: the Roomba baud probe at each rate, bump -> wheels stopped (the time
from the emulator raising the bump bit to it receiving Drive Direct 0,0), the URG handshake and
its reconnect after an unplug, and the gas bridge's time to first sample.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
from swarmd.progress import progress_bar

from drivers.gas.bridge import Channel, GasBridge
from drivers.roomba.base import RoombaBase
from drivers.urg.ranger import UrgRanger
from sim.emulators.gas import GasBridgeEmulator
from sim.emulators.roomba import RoombaEmulator
from sim.emulators.urg import UrgEmulator


def _wait(pred, timeout=5.0, step=0.0005):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return time.monotonic()
        time.sleep(step)
    raise TimeoutError("condition not met")


def _ms(xs):
    xs = sorted(1000 * x for x in xs)
    return {"median_ms": round(statistics.median(xs), 1), "max_ms": round(xs[-1], 1), "n": len(xs)}


def baud_probe(rate: int, repeats: int) -> dict:
    times = []
    for _ in range(repeats):
        e = RoombaEmulator(baudrate=rate)
        b = RoombaBase(e.path)
        t0 = time.monotonic()
        b.open()
        times.append(time.monotonic() - t0)
        b.close()
        e.close()
    return _ms(times)


def bump_stop(repeats: int) -> dict:
    e = RoombaEmulator()
    b = RoombaBase(e.path)
    b.open()
    _wait(lambda: b.state().frames > 0)
    times = []
    try:
        for _ in progress_bar(range(repeats), desc="bump->stop"):
            b.drive(0.2, 0.0)
            _wait(lambda: e.right_mm_s == 200)
            t0 = time.monotonic()
            e.set_hazards(bump_left=True)
            t1 = _wait(lambda: e.right_mm_s == 0)
            times.append(t1 - t0)
            e.set_hazards(bump_left=False)
            _wait(lambda: b.state().faults == ())
    finally:
        b.close()
        e.close()
    return _ms(times)


def urg_reconnect(repeats: int) -> dict:
    e = UrgEmulator()
    e.set_scan(np.full(683, 2.0), np.linspace(-2.1, 2.1, 683))
    u = UrgRanger(e.path)
    t0 = time.monotonic()
    u.open()
    handshake = time.monotonic() - t0
    times = []
    try:
        for _ in progress_bar(range(repeats), desc="urg replug"):
            _wait(lambda: u.faults() == ())
            e.unplug()
            _wait(lambda: "serial:urg" in u.faults())
            t0 = time.monotonic()
            e.replug()
            s_before = u.latest().t
            _wait(lambda: u.faults() == () and u.latest().t > s_before, timeout=10)
            times.append(time.monotonic() - t0)
    finally:
        u.close()
        e.close()
    return {"handshake_ms": round(1000 * handshake, 1), "replug_to_scan": _ms(times)}


def gas_first_sample(repeats: int) -> dict:
    times = []
    for _ in range(repeats):
        e = GasBridgeEmulator()
        g = GasBridge(e.path, [Channel("a")])
        t0 = time.monotonic()
        g.open()
        _wait(lambda: g.latest() is not None)
        times.append(time.monotonic() - t0)
        g.close()
        e.close()
    return _ms(times)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim.emulators.measure", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=20)
    a = p.parse_args(argv)
    n = max(1, a.repeats)
    out = {f"baud_probe_{r}": baud_probe(r, max(1, n // 4)) for r in (115200, 57600, 19200)}
    out["bump_to_stop"] = bump_stop(n)
    out["urg"] = urg_reconnect(max(1, n // 4))
    out["gas_open_to_first_sample"] = gas_first_sample(max(1, n // 4))
    for k, v in out.items():
        print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
