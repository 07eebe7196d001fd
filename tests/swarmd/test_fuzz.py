"""Bad input on every key an agent subscribes to: dropped and counted by cause, the loop goes on."""

import math
import random
import threading

import msgpack
import zenoh

from sim.processes import SimSwarm
from sim.trial import TrialSetup
from swarmd import keys
from swarmd.zenoh_config import loopback_settings, to_zenoh_config

REGION = (14.6, 15.4, 19.6, 20.4)
#: the cell (swarmd/scope.py, 1 m at 5 m/s) at the middle of REGION: every robot there hears it
CELL = (15, 20)


def fuzz_payloads(rng: random.Random):
    """Random bytes, msgpack of the wrong shape, NaN/inf, huge payloads, old schema versions."""
    state = {"v": 1, "robot": "r01", "seq": 10**12, "tick": 0, "t": 0.0, "pose": [1.0, 2.0, 0.0],
             "wind": [5.0, 0.0], "gas": 0.0, "detection": False}
    while True:
        k = rng.randrange(8)
        if k == 0:
            yield bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
        elif k == 1:
            yield msgpack.packb(rng.choice([[1, 2, 3], "state", 42, None, {"v": 1}, {1: 2}]))
        elif k == 2:
            bad = dict(state, pose=[math.nan, 0.0, 0.0])
            yield msgpack.packb(bad)
        elif k == 3:
            yield msgpack.packb(dict(state, gas=math.inf))
        elif k == 4:
            yield b"\x81" + b"\xa1v\x01" + b"x" * rng.randrange(10_000, 200_000)
        elif k == 5:
            yield msgpack.packb(dict(state, v=0))  # an old schema version
        elif k == 6:
            yield msgpack.packb({"v": 1, "cmd": "estop!", "params": {}})  # not a command
        else:
            yield msgpack.packb({"v": 1, "cmd": "params", "params": {"mu1": [1, 2]}})


def test_fuzz_every_subscribed_key():
    with SimSwarm(3, {"wind": {"speed_mps": 5.0}}, seed=1) as swarm:
        baseline = swarm.run_trial(TrialSetup(seed=2, seconds=10, release_region=REGION))
        sid = swarm.swarm_id
        targets = [keys.state_in_cell(sid, "r01", CELL), keys.state_in_cell(sid, "intruder", CELL), keys.control(sid),
                   keys.robot_control(sid, "r00"), keys.sim_obs(sid, "r02"), keys.wind(sid),
                   keys.pose_fix(sid, "r01")]
        stop = threading.Event()
        sent = {"n": 0}

        def fuzzer():
            rng = random.Random(7)
            gen = fuzz_payloads(rng)
            with zenoh.open(to_zenoh_config(loopback_settings("client", connect=[swarm.endpoint]))) as s:
                while not stop.is_set():
                    s.put(rng.choice(targets), next(gen))
                    sent["n"] += 1
                    stop.wait(0.002)

        th = threading.Thread(target=fuzzer, daemon=True)
        th.start()
        try:
            out = swarm.run_trial(TrialSetup(seed=2, seconds=40, release_region=REGION))
        finally:
            stop.set()
            th.join(10)
        # the last status of each agent carries its counters
        drops: dict[str, int] = {}
        for st in swarm.server.status.values():
            for k, v in st["drops"].items():
                drops[k] = drops.get(k, 0) + v
        alive = all(p.poll() is None for p in swarm.procs.values())
    assert alive and not out["lost_robots"] and out["late_ticks"] == 0
    assert sent["n"] > 300
    for cause in ("state:not_msgpack", "state:not_a_map", "state:non_finite", "state:too_large",
                  "state:bad_version", "control:bad_field", "sim_obs:not_msgpack"):
        assert drops.get(cause, 0) > 0, (cause, drops)
    # the loop kept its pace: the fuzzed trial ran at a comparable tick rate to the clean one
    rate_clean = baseline["ticks"] / baseline["wall_seconds"]
    rate_fuzz = out["ticks"] / out["wall_seconds"]
    assert rate_fuzz > 0.3 * rate_clean, (rate_clean, rate_fuzz)
    fm = out["formation_error"]
    assert fm["gap_max_rel_error"] < 0.1 and fm["along_wind_spread_m"] < 0.1 * out["d1_m"], fm
