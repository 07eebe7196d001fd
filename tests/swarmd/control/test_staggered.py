"""The third formation (two staggered rows, swarmd/control/staggered.py), the formations table it is
registered in, and the "settled" establishment rule that treats every formation alike."""

import numpy as np
import pytest

from sim.batch import BatchEngine
from sim.trial import TrialSetup
from swarmd.control import ControlParams, formations, swarm_formation_forces
from swarmd.control.formations import EstablishLimits, EstablishmentDetector
from swarmd.control.staggered import DEPTH_D1, neighbourhood_ranks, range_d1, staggered_metric
from swarmd.errors import ConfigError
from swarmd.law import EQ9

WIND_X = np.array([1.0, 0.0])


def _ideal(n, d1, origin=(10.0, 10.0)):
    lay = formations.get("staggered").layout(n, d1)
    return np.asarray(origin) + lay  # wind +x: along = x, across = y


def test_registered_with_its_own_metric_test_and_layout():
    assert formations.names() == ("line", "hyperball", "staggered")
    f = formations.get("staggered")
    assert f.per_robot and f.range_d1(10) == pytest.approx(1.05 * np.hypot(4.5, DEPTH_D1))
    lay = f.layout(5, 1.0)
    # ranks 0, 2, 4 in front (along 0), 1, 3 five D1 behind; D1/2 apart across
    assert lay[:, 0].tolist() == [0.0, 5.0, 0.0, 5.0, 0.0]
    assert np.allclose(np.diff(lay[:, 1]), 0.5)
    assert ControlParams(formation="staggered").formation == "staggered"
    with pytest.raises(ConfigError):
        ControlParams(formation="ring")


def test_metric_by_hand():
    d1 = 1.0
    m = staggered_metric(_ideal(6, d1), WIND_X, d1)
    assert m["error"] == pytest.approx(0.0, abs=1e-12) and m["alternates"] and m["n_groups"] == 1
    assert m["gap_mean_m"] == pytest.approx(0.5) and m["row_spread_m"] == pytest.approx(0.0)
    assert formations.formation_holds(_ideal(6, d1), WIND_X, d1, "staggered")[0]
    # one robot of the back row 1 m short of its row: its two steps are 4 m, |4 - 5| / D1 = 1 each
    bent = _ideal(6, d1)
    bent[3, 0] -= 1.0
    m = staggered_metric(bent, WIND_X, d1)
    assert m["step_max_rel_error"] == pytest.approx(1.0) and m["row_spread_m"] == pytest.approx(1.0)
    assert not formations.formation_holds(bent, WIND_X, d1, "staggered")[0]
    # a cross-wind line is no zigzag
    line = np.column_stack([np.zeros(4), np.arange(4) * 0.5])
    assert not formations.formation_holds(line, WIND_X, d1, "staggered")[0]


def test_ranks_are_each_robots_view_of_the_whole_swarm():
    # owner 0 sees neighbours at cross-wind offsets +1, -1, +2 (relative to itself): ranks from the right
    y = np.array([1.0, -1.0, 2.0])
    rank_i, rank_j = neighbourhood_ranks(y, np.zeros(3, dtype=np.int64), np.ones(3, dtype=bool))
    assert rank_i.tolist() == [1, 1, 1] and rank_j.tolist() == [2, 0, 3]
    # an edge beyond Delta_d (masked) is not counted
    rank_i, rank_j = neighbourhood_ranks(y, np.zeros(3, dtype=np.int64), np.array([True, False, True]))
    assert rank_i.tolist() == [0, 0, 0] and rank_j[[0, 2]].tolist() == [1, 2]


def test_forces_are_equal_and_opposite_and_vanish_on_the_layout():
    params = ControlParams(formation="staggered", d1_m=1.0, delta_d_factor=8.0)
    rng = np.random.default_rng(3)
    pos = rng.uniform(0.0, 3.0, (7, 2))
    f = swarm_formation_forces(pos, WIND_X, params, EQ9)
    assert np.allclose(f.sum(axis=0), 0.0, atol=1e-9)  # every robot sees all: one ranking, pair forces cancel
    assert np.abs(f).max() > 0.1
    f = swarm_formation_forces(_ideal(7, 1.0), WIND_X, params, EQ9)
    assert np.abs(f).max() < 1e-9


def test_ten_robots_assemble_two_rows_from_a_compact_release():
    world = {"arena": {"width_m": 30, "height_m": 30}, "wind": {"speed_mps": 0.5}, "plume": {"source_xy": [2, 15]},
             "laser": {"beams": 32}}
    engine = BatchEngine(10, world, control={"delta_d_factor": 7.5})
    setups = [TrialSetup(seed=s, formation="staggered", d1_m=1.0, seconds=120.0, record_trajectory=False,
                         release_region=(14.0, 15.5, 14.0, 15.5)) for s in range(3)]
    for out in engine.run_trials(setups):
        m = out["formation_metric"]
        assert m["alternates"] and m["n_groups"] == 1 and m["error"] < 0.05, m


# ---------------------------------------------------------------- the "settled" rule


def test_settled_rule_by_hand():
    d1 = 1.0
    lim = EstablishLimits(rule="settled", hold_s=2.0, settle_mps=0.02)  # 4 cm over the hold
    cluster = np.array([[0.0, 0.0], [0.7, 0.0], [0.35, 0.6]])
    det = EstablishmentDetector("hyperball", d1, WIND_X, lim)
    # the shape rule refuses this cluster (nearest neighbours 0.7 D1, 30 % off)
    assert not formations.formation_holds(cluster, WIND_X, d1, "hyperball")[0]
    assert det.update(0.0, cluster) is None
    assert det.update(1.0, cluster + [0.03, 0.0]) is None  # moved 3 cm: still within the hold
    assert det.update(2.0, cluster + [0.035, 0.0]) == 2.0
    det = EstablishmentDetector("line", d1, WIND_X, lim)
    det.update(0.0, cluster)
    assert det.update(1.0, cluster + [0.05, 0.0]) is None  # 5 cm: the hold starts again
    assert det.update(2.5, cluster + [0.05, 0.0]) is None and det.update(3.0, cluster + [0.05, 0.0]) == 3.0
    split = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 8.0]])
    det = EstablishmentDetector("line", d1, WIND_X, lim)
    assert all(det.update(float(t), split) is None for t in range(6))  # never one group
    with pytest.raises(ConfigError) as e:
        EstablishLimits.from_mapping({"rule": "quiet"})
    assert e.value.field == "established.rule"


def test_settled_rule_establishes_the_hyperball_the_shape_rule_penalises():
    world = {"arena": {"width_m": 30, "height_m": 30}, "wind": {"speed_mps": 0.5}, "plume": {"source_xy": [2, 15]},
             "laser": {"beams": 32}}
    engine = BatchEngine(10, world)
    base = dict(formation="hyperball", d1_m=1.22, time_limit_s=5.0, max_formation_s=90.0, record_trajectory=False,
                release_region=(14.0, 15.5, 14.0, 15.5))
    shape = engine.run_trials([TrialSetup(seed=s, **base) for s in range(4)])
    settled = engine.run_trials([TrialSetup(seed=s, established={"rule": "settled", "hold_s": 5.0}, **base)
                                 for s in range(4)])
    assert all(o["established"] for o in settled)
    assert sum(o["established"] for o in shape) < 4  # nearest neighbours settle 26 % off D1, near the limit
