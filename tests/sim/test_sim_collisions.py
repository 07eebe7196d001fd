import math

import numpy as np
import pytest

from swarmd.driver import Command
from sim.world import World
from swarmd.errors import ConfigError

R = 0.1


def _world(**arena):
    return World({"laser": {"enabled": False}, "plume": {"source_xy": [1.0, 5.0]},
                  "arena": {"width_m": 10.0, "height_m": 10.0, **arena}}, seed=0)


def _drive(w, cmds, ticks):
    for _ in range(ticks):
        w.step(cmds)


def test_head_on_robots_stop_and_count_once():
    w = _world()
    w.add_robot("a", (4.0, 5.0, 0.0))
    w.add_robot("b", (5.0, 5.0, math.pi))
    _drive(w, {"a": Command(0.1, 0.0), "b": Command(0.1, 0.0)}, 200)
    p = w.poses()
    gap = p["b"][0] - p["a"][0]
    assert gap >= 2 * R  # never overlap
    assert gap < 2 * R + 0.03  # they got to contact
    assert w.stats["collisions_robot"] == 1  # one contact, however long they push
    assert w.stats["collisions_obstacle"] == 0
    assert w.observe("a").extra["blocked"] or w.observe("b").extra["blocked"]


def test_robot_wall_prevented_and_counted_once():
    w = _world()
    w.add_robot("a", (9.0, 5.0, 0.0))
    _drive(w, {"a": Command(0.1, 0.0)}, 300)
    x = w.poses()["a"][0]
    assert 10.0 - R - 0.011 < x <= 10.0 - R
    assert w.stats == {"collisions_robot": 0, "collisions_obstacle": 1}
    # back off well clear, then drive in again: a second contact
    _drive(w, {"a": Command(-0.1, 0.0)}, 40)
    _drive(w, {"a": Command(0.1, 0.0)}, 100)
    assert w.stats["collisions_obstacle"] == 2


def test_robot_polygon_prevented():
    w = _world(obstacles=[[[5.0, 4.0], [6.0, 4.0], [6.0, 6.0], [5.0, 6.0]]])
    w.add_robot("a", (3.0, 5.0, 0.0))
    _drive(w, {"a": Command(0.1, 0.0)}, 400)
    x = w.poses()["a"][0]
    assert 5.0 - R - 0.011 < x <= 5.0 - R
    assert w.stats["collisions_obstacle"] == 1
    # sliding along the face, 5 mm off it, is free
    w.add_robot("b", (5.0 - R - 0.005, 3.0, math.pi / 2))
    _drive(w, {"b": Command(0.1, 0.0)}, 50)
    assert w.poses()["b"][1] == pytest.approx(3.0 + 0.1 * (0.02 + 0.04 + 0.06 + 0.08) + 0.01 * 46)
    assert w.stats["collisions_obstacle"] == 1


def test_pushed_chain_of_three_never_overlaps():
    w = _world()
    for i, x in enumerate((3.0, 3.5, 4.0)):
        w.add_robot(f"r{i}", (x, 5.0, math.pi if i == 1 else 0.0))
    _drive(w, {"r0": Command(0.1, 0.0), "r1": Command(0.1, 0.0), "r2": Command(-0.1, 0.0)}, 100)
    xy = np.array([p[:2] for p in w.poses().values()])
    d = np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1)) + np.eye(3) * 9
    assert d.min() >= 2 * R
    assert w.stats["collisions_robot"] >= 1


def test_add_robot_rejects_overlaps():
    w = _world(obstacles=[[[5.0, 4.0], [6.0, 4.0], [6.0, 6.0], [5.0, 6.0]]])
    w.add_robot("a", (2.0, 2.0, 0.0))
    with pytest.raises(ConfigError, match="another robot"):
        w.add_robot("b", (2.15, 2.0, 0.0))
    with pytest.raises(ConfigError, match="obstacle"):
        w.add_robot("c", (5.5, 5.0, 0.0))
    with pytest.raises(ConfigError, match="obstacle"):
        w.add_robot("c", (0.05, 5.0, 0.0))
    with pytest.raises(ConfigError) as info:
        w.add_robot("a", (7.0, 7.0, 0.0))
    assert info.value.field == "robot_id"
    with pytest.raises(ConfigError) as info:
        w.step({"ghost": Command(0.1, 0.0)})
    assert info.value.field == "commands"
    with pytest.raises(ConfigError) as info:
        w.step({"a": Command(float("nan"), 0.0)})
    assert info.value.field == "commands.a"


def test_random_release_is_collision_free_and_separated():
    w = World({"laser": {"enabled": False}, "arena": {"obstacles": [[[20, 18], [22, 18], [22, 22], [20, 22]]]}}, seed=5)
    ids = [f"r{i:02d}" for i in range(30)]
    w.random_release(ids, region=(18.0, 26.0, 15.0, 25.0), min_separation_m=0.5)
    assert w.robot_ids == sorted(ids)
    xy = np.array([w.poses()[r][:2] for r in ids])
    d = np.sqrt(((xy[:, None] - xy[None]) ** 2).sum(-1)) + np.eye(len(ids)) * 99
    assert d.min() >= 0.5
    assert (w.arena.clearance(xy, R) >= 0).all()
    assert ((xy[:, 0] >= 18) & (xy[:, 0] <= 26) & (xy[:, 1] >= 15) & (xy[:, 1] <= 25)).all()
    with pytest.raises(ConfigError) as info:
        w.random_release(["x"], region=(0, 100, 0, 1))
    assert info.value.field == "region"
    with pytest.raises(ConfigError, match="cannot place"):
        w.random_release([f"z{i}" for i in range(50)], region=(1.0, 2.0, 1.0, 2.0), min_separation_m=0.5)
