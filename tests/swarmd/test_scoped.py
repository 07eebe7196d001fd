"""Spatially scoped subscriptions (swarmd/scope.py, issue 10): Zenoh delivers each agent only its
neighbourhood's states, no neighbour within Delta_d is ever missed (checked against the world,
tick by tick, while robots cross cell borders), runs stay deterministic, and faults at scale
(a killed host of agents) neither deadlock the lockstep nor keep the lines from re-forming."""

import os
import signal
import threading
import time

import numpy as np
import pytest
import zenoh

from sim.processes import SimSwarm
from sim.trial import TrialSetup
from swarmd import keys
from swarmd.control.brain import within_range
from swarmd.control.metrics import formation_error
from swarmd.scope import Scope, cells_within
from swarmd.zenoh_config import loopback_settings, to_zenoh_config

DELTA_D = 1.0  # at 5 m/s with the default control parameters; also the cell side


def test_scope_covers_delta_d_and_has_hysteresis():
    sc = Scope(1.0)
    rng = np.random.default_rng(0)
    x, y = 0.5, 0.5
    for _ in range(2000):
        x, y = x + rng.normal(0, 0.05), y + rng.normal(0, 0.05)
        sc.update(x, y, DELTA_D + 0.1)
        assert cells_within(x, y, DELTA_D, 1.0) <= sc.cells  # every point within Delta_d is heard
    assert sc.changes < 400  # a random walk over borders does not re-declare every step
    assert len(sc.cells) <= 25


def test_no_neighbour_within_delta_d_is_ever_missed_and_delivery_is_counted():
    n = 12
    # a cross-wind strip 8 m long: the robots start in different cells and move across borders
    with SimSwarm(n, {"wind": {"speed_mps": 5.0}}, seed=2, agents_per_process=3) as swarm:
        assert swarm.cell_m == pytest.approx(DELTA_D)
        swarm.server.delivery_log = []
        truth: dict = {}

        def progress(world):  # after step k-1: the poses the robots observe at tick k (no pose noise)
            poses = np.array([world.poses()[r][:2] for r in world.robot_ids])
            for i, r in enumerate(world.robot_ids):
                truth[(world.tick, r)] = int(within_range(poses[i] - np.delete(poses, i, axis=0), DELTA_D).sum())

        out = swarm.run_trial(TrialSetup(seed=5, seconds=40, release_region=(14.5, 15.5, 16.0, 24.0)),
                              progress=progress)
        log = swarm.server.delivery_log
    assert out["late_ticks"] == 0 and not out["lost_robots"]
    checked = 0
    for tick, robot, heard, near in log:
        if (tick, robot) in truth:
            assert near == truth[(tick, robot)], (tick, robot, near, truth[(tick, robot)])
            checked += 1
        assert near <= heard <= n - 1
    assert checked > 0.9 * n * out["ticks"]
    d = out["delivery"]
    assert d["states_per_agent_tick"] < n - 1  # scoped: fewer than every robot
    assert d["states_per_agent_tick"] <= 3 * max(1.0, d["neighbours_per_agent_tick"])


def test_scoped_and_unscoped_runs_give_the_same_trajectory():
    setup = TrialSetup(seed=3, seconds=15, release_region=(14.5, 15.5, 18.0, 22.0))
    runs = []
    for scoped in (True, False):
        with SimSwarm(6, {"wind": {"speed_mps": 5.0}}, seed=1, scoped=scoped, agents_per_process=3) as swarm:
            runs.append(swarm.run_trial(setup))
    assert runs[0]["trajectory"] == runs[1]["trajectory"]
    assert runs[0]["delivery"]["states_per_agent_tick"] < runs[1]["delivery"]["states_per_agent_tick"]


def test_a_killed_host_of_agents_at_scale():
    """60 robots in 6 agent hosts along a cross-wind front; one host (10 robots, 1/6 of the swarm)
    SIGKILLed mid-run: the survivors drop them at once (token), the lockstep goes on, and the
    robots left form cross-wind lines again. (10 % of a 100-robot swarm, the issue's case, is
    bench/scoped_scale.py's --kill run: 100 agents are too slow for the suite.)"""
    n = 60
    y0, y1 = 4.0, 36.0
    with SimSwarm(n, {"wind": {"speed_mps": 5.0}}, seed=4, agents_per_process=10) as swarm:
        killed: dict = {}
        host = swarm.procs["r20"]  # robots r20..r29

        def progress(world):
            if world.tick == 80 and not killed:
                killed["wall"] = time.monotonic()
                host.send_signal(signal.SIGKILL)
            if killed and "dropped" not in killed and len(swarm.server.lost) == 10:
                killed["dropped"] = time.monotonic()

        out = swarm.run_trial(TrialSetup(seed=8, seconds=40, release_region=(14.0, 15.0, y0, y1),
                                         min_separation_m=0.45), progress=progress)
    assert sorted(x["robot"] for x in out["lost_robots"]) == [f"r{i}" for i in range(20, 30)]
    assert killed["dropped"] - killed["wall"] < 2.0  # within the 2 s lease (the tokens go at once)
    assert out["late_ticks"] == 0 and out["sim_seconds"] >= 40 - 1e-9  # no deadlock: the run went on
    final = np.array(out["final_poses"])[:, :2]
    # every group of robots (linked within Delta_d) is a cross-wind line again
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(final).query_pairs(DELTA_D, output_type="ndarray")
    adj = np.zeros((len(final), len(final)), dtype=bool)
    adj[pairs[:, 0], pairs[:, 1]] = True
    _k, labels = connected_components(adj, directed=False)
    d1 = out["d1_m"]
    in_lines = 0
    for g in set(labels):
        members = final[labels == g]
        if len(members) < 2:
            continue
        m = formation_error(members, np.array([1.0, 0.0]), d1)
        # a cross-wind line (eq 12 reaches D2 = 1.5 D1 only, so a hole wider than that stays: the
        # law's known property, docs/control.md)
        assert m["along_wind_spread_m"] <= 0.5 * d1, m
        in_lines += len(members) if len(members) >= 3 else 0
    assert in_lines >= 0.8 * len(final)


def test_liveliness_beyond_256_tokens():
    """Every liveliness query and history subscriber of the project sees 300 live robots (the
    default handler of eclipse-zenoh 1.10.2 hangs beyond ~256)."""
    from sim.server import SimServer
    from swarmd.bus import open_session
    from swarmd.peers import PeerTable
    from swarmd.zenoh_config import ZenohSettings, free_tcp_port

    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_session(ZenohSettings(mode="router", listen=[ep], gossip=False))
    holder = zenoh.open(to_zenoh_config(loopback_settings("client", connect=[ep])))
    ids = [f"r{i:03d}" for i in range(300)]
    tokens = [holder.liveliness().declare_token(keys.liveliness("big", r)) for r in ids]
    try:
        # the sim server's history subscriber
        s1 = zenoh.open(to_zenoh_config(loopback_settings("client", connect=[ep])))
        server = SimServer(s1, "big")
        assert server.wait_for_robots(ids, 10.0) == set()
        server.close()
        s1.close()
        # the agent's token subscriber feeds its peer table
        s2 = zenoh.open(to_zenoh_config(loopback_settings("client", connect=[ep])))
        table = PeerTable("me", 1.5)
        got = threading.Event()

        def on_token(sample):
            table.token(keys.robot_of(str(sample.key_expr)), sample.kind == zenoh.SampleKind.PUT)
            if len(table.alive()) == 300:
                got.set()

        sub = s2.liveliness().declare_subscriber(keys.liveliness_all("big"), on_token, history=True)
        assert got.wait(10.0)
        sub.undeclare()
        s2.close()
        # the console's queries: swarm ls (live_tokens) and the steering commands (Commander)
        from swarmd.cli.connect import live_tokens
        from swarmd.station import Commander

        s3 = zenoh.open(to_zenoh_config(loopback_settings("client", connect=[ep])))
        assert live_tokens(s3, 5.0, "big").swarms.get("big") == set(ids)
        commander = Commander(s3, "big")
        assert commander.robots(5.0) == ids
        s3.close()
    finally:
        for t in tokens:
            t.undeclare()
        holder.close()
        router.close()
