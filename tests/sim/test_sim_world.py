import numpy as np
import pytest

from swarmd.driver import Command, Observation
from sim.world import World
from swarmd.errors import ConfigError

IDS = [f"r{i}" for i in range(6)]


def _run(cfg, seed, ticks=120, ids=IDS):
    w = World(cfg, seed=seed)
    w.random_release(ids, region=(6.0, 14.0, 15.0, 25.0))
    rng = np.random.default_rng(99)  # the same command sequence for every run
    out = []
    for _ in range(ticks):
        cmds = {r: Command(float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-1, 1))) for r in w.robot_ids}
        w.step(cmds)
        out.append([w.observe(r) for r in w.robot_ids])
    return w, out


def _same(a: Observation, b: Observation) -> bool:
    return (a.t == b.t and a.tick == b.tick and a.gas == b.gas and a.detection == b.detection
            and np.array_equal(a.pose, b.pose) and np.array_equal(a.velocity, b.velocity)
            and np.array_equal(a.wind, b.wind) and np.array_equal(a.ranges, b.ranges)
            and a.extra == b.extra)


NOISY = {"wind": {"meander_amplitude_rad": 0.2}, "gas": {"noise_std": 1e-4},
         "laser": {"noise_std_m": 0.01}, "pose": {"noise_std_m": 0.01}}


@pytest.mark.parametrize("model", ["gaussian", "filament"])
def test_same_seed_same_observations(model):
    cfg = {**NOISY, "plume": {"model": model}}
    w1, a = _run(cfg, 7)
    w2, b = _run(cfg, 7)
    assert all(_same(x, y) for xs, ys in zip(a, b) for x, y in zip(xs, ys))
    assert w1.stats == w2.stats
    _, c = _run(cfg, 8)
    assert not all(_same(x, y) for xs, ys in zip(a, c) for x, y in zip(xs, ys))


def test_observation_fields():
    w = World({}, seed=0)
    w.add_robot("b", (10.0, 20.0, 0.5))
    w.add_robot("a", (10.0, 21.0, 0.0))
    assert w.robot_ids == ["a", "b"]
    w.step({"a": Command(0.05, 0.0)})
    o = w.observe("b")
    assert isinstance(o, Observation)
    assert o.tick == 1 and o.t == pytest.approx(0.1) and w.t == o.t and w.tick == 1
    assert o.swarm_size == 2 and o.faults == ()
    np.testing.assert_allclose(o.pose, [10.0, 20.0, 0.5])
    np.testing.assert_allclose(o.wind, [1.0, 0.0])
    assert o.ranges.shape == (683,) and "concentration" in o.extra
    assert set(w.poses()) == {"a", "b"}
    assert _same(o, w.observe("b"))  # observing changes nothing
    w.remove_robot("a")
    assert w.robot_ids == ["b"] and w.observe("b").swarm_size == 1
    with pytest.raises(ConfigError):
        w.observe("a")


def test_adding_a_robot_does_not_perturb_plume_or_others():
    cfg = {**NOISY, "plume": {"model": "filament"}}
    w1 = World(cfg, seed=3)
    w2 = World(cfg, seed=3)
    w1.add_robot("a", (10.0, 20.0, 0.0))
    w2.add_robot("a", (10.0, 20.0, 0.0))
    w2.add_robot("z", (20.0, 10.0, 0.0))  # far away, never interacts with "a"
    for _ in range(100):
        w1.step({"a": Command(0.05, 0.1)})
        w2.step({"a": Command(0.05, 0.1)})
    np.testing.assert_array_equal(w1.plume.pos, w2.plume.pos)
    assert _same(w1.observe("a"), w2.observe("a"))


def test_reset_gives_a_fresh_identical_world():
    cfg = {**NOISY, "plume": {"model": "filament"}}
    w, first = _run(cfg, 5, ticks=50)
    w.reset(5)
    assert w.robot_ids == [] and w.t == 0.0 and w.tick == 0
    assert w.stats == {"collisions_robot": 0, "collisions_obstacle": 0}
    w.random_release(IDS, region=(6.0, 14.0, 15.0, 25.0))
    rng = np.random.default_rng(99)
    for k in range(50):
        cmds = {r: Command(float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-1, 1))) for r in w.robot_ids}
        w.step(cmds)
        assert all(_same(w.observe(r), o) for r, o in zip(w.robot_ids, first[k]))
    with pytest.raises(ConfigError):
        w.reset(-1)


def test_wind_at_and_plume_api():
    w = World({"wind": {"speed_mps": 2.0, "direction_rad": np.pi / 2}}, seed=0)
    np.testing.assert_allclose(w.wind_at(np.zeros((3, 2))), [[0.0, 2.0]] * 3, atol=1e-12)
    np.testing.assert_array_equal(w.plume.source_xy, [3.0, 20.0])
    xs, ys = np.linspace(0, 30, 7), np.linspace(0, 40, 5)
    g = w.plume.grid(xs, ys)
    assert g.shape == (5, 7)
    # the plume now points along +y from the source
    assert w.plume.concentration(np.array([[3.0, 30.0]]))[0] > 0
    assert w.plume.concentration(np.array([[13.0, 20.0]]))[0] == 0
