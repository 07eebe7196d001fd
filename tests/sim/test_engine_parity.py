"""The guard that keeps the two engines equal: for the same seed and configuration, the processes
engine (real swarmd agents over Zenoh, sim/processes.py) and the batch engine (arrays in one
process, sim/batch.py) give bit-identical trajectories and the same trial outcomes.

Why bit-identical is possible: both run the same world (sim/world.py) and the same brain
(swarmd.control.brain_step); the batch engine hands each robot's brain exactly what an agent
receives over the lockstep wire (float32 ranges, the beam angles rebuilt from angle_min and
angle_step, float64 poses and winds) and its peers in robot-id order, and both sum a robot's
neighbour forces in that order from 0.0 (np.bincount). Where it would not hold (a numpy build
whose transcendental functions round differently for arrays of different lengths), the
tolerance below is the fallback the issue allows, and the test reports which one held.
"""

import numpy as np
import pytest

from sim.batch import BatchEngine
from sim.processes import SimSwarm
from sim.trial import TrialSetup

SECONDS = 60.0
OUTCOME_FIELDS = ("robots", "robot_ids", "formation", "d1_m", "established", "time_to_formation_s",
                  "first_detection", "detected_within_limit", "collisions", "ticks", "sim_seconds")


def _run_both(n, world, setups):
    with SimSwarm(n, world, seed=0) as swarm:
        proc = [swarm.run_trial(s) for s in setups]
    batch = BatchEngine(n, world).run_trials(setups)
    return proc, batch


def _compare(proc, batch):
    worst = 0.0
    for p, b in zip(proc, batch):
        assert p["engine"] == "processes" and b["engine"] == "batch"
        for f in OUTCOME_FIELDS:
            assert p[f] == b[f], f
        tp, tb = p["trajectory"], b["trajectory"]
        assert len(tp) == len(tb) and len(tp) > 0
        a = np.array([r[3:9] for r in tp], dtype=float)
        c = np.array([r[3:9] for r in tb], dtype=float)
        assert [r[:3] for r in tp] == [r[:3] for r in tb]
        worst = max(worst, float(np.abs(a - c).max()))
        np.testing.assert_allclose(p["final_poses"], b["final_poses"], rtol=0, atol=1e-9)
    assert worst <= 1e-9, f"trajectories differ by {worst:.3g}"
    return worst


@pytest.mark.parametrize("plume", ["gaussian", "filament"])
def test_three_robots_same_trajectories(plume):
    world = {"wind": {"speed_mps": 1.0}, "plume": {"model": plume}}
    setups = [TrialSetup(seed=s, seconds=SECONDS) for s in (11, 12)]
    worst = _compare(*_run_both(3, world, setups))
    print(f"3 robots, {plume}: largest difference {worst:.3g} m ({'bit-identical' if worst == 0 else 'within 1e-9'})")


@pytest.mark.parametrize("plume", ["gaussian", "filament"])
def test_ten_robots_same_trajectories_and_detection_trials(plume):
    world = {"wind": {"speed_mps": 5.0, "meander_amplitude_rad": 0.1}, "plume": {"model": plume},
             "gas": {"noise_std": 1e-4}, "pose": {"noise_std_m": 0.002}}
    setups = [TrialSetup(seed=21, seconds=SECONDS),
              TrialSetup(seed=22, time_limit_s=20.0, max_formation_s=SECONDS)]
    worst = _compare(*_run_both(10, world, setups))
    print(f"10 robots, {plume}: largest difference {worst:.3g} m ({'bit-identical' if worst == 0 else 'within 1e-9'})")


def test_hyperball_and_obstacles_same_trajectories():
    """The other formation, and robots close to walls and obstacles (the laser's reach cut)."""
    world = {"arena": {"width_m": 6.0, "height_m": 6.0, "obstacles": [[[3.0, 2.6], [3.4, 2.6], [3.4, 3.4], [3.0, 3.4]]]},
             "wind": {"speed_mps": 2.0}, "plume": {"source_xy": [0.5, 3.0]}}
    setups = [TrialSetup(seed=31, seconds=40.0, formation="hyperball", release_region=(3.6, 4.6, 2.4, 3.6)),
              TrialSetup(seed=32, seconds=40.0, release_region=(2.2, 2.9, 2.5, 3.5))]
    worst = _compare(*_run_both(4, world, setups))
    print(f"hyperball + obstacles: largest difference {worst:.3g} m")
