import math

import numpy as np
import pytest

from sim.config import URG_FOV_RAD
from sim.world import World


def _world(**arena):
    return World({"plume": {"source_xy": [1.0, 5.0]},
                  "arena": {"width_m": 10.0, "height_m": 10.0, **arena}}, seed=0)


def _beam(obs, angle):
    i = int(np.argmin(np.abs(obs.range_angles - angle)))
    return obs.ranges[i], obs.range_angles[i]


def test_urg_geometry():
    w = _world()
    w.add_robot("a", (5.0, 5.0, 0.0))
    obs = w.observe("a")
    assert obs.ranges.shape == (683,) and obs.range_angles.shape == (683,)
    assert obs.range_angles[0] == pytest.approx(-URG_FOV_RAD / 2)
    assert obs.range_angles[-1] == pytest.approx(URG_FOV_RAD / 2)
    assert math.degrees(URG_FOV_RAD) == pytest.approx(239.77, abs=0.01)
    assert np.diff(obs.range_angles) == pytest.approx(2 * math.pi / 1024)


def test_wall_at_known_distance():
    w = _world()
    w.add_robot("a", (7.0, 5.0, 0.0))  # east wall 3 m ahead
    obs = w.observe("a")
    r, a = _beam(obs, 0.0)
    assert r == pytest.approx(3.0 / math.cos(a), abs=1e-6)
    # every beam that hits the east wall reads 3 / cos(angle) exactly
    east = np.abs(obs.range_angles) < math.atan2(2.0, 3.0)
    np.testing.assert_allclose(obs.ranges[east], 3.0 / np.cos(obs.range_angles[east]), rtol=2e-7)  # float32, as on the wire


def test_rotated_robot_and_polygon():
    w = _world(obstacles=[[[2.0, 8.0], [8.0, 8.0], [8.0, 9.0], [2.0, 9.0]]])
    w.add_robot("a", (5.0, 6.0, math.pi / 2))  # facing +y, polygon face at y = 8
    r, a = _beam(w.observe("a"), 0.0)
    assert r == pytest.approx(2.0 / math.cos(a), abs=1e-6)


def test_beams_hitting_nothing_read_inf():
    w = World({"arena": {"width_m": 30.0, "height_m": 40.0}}, seed=0)
    w.add_robot("a", (15.0, 20.0, 0.0))  # walls 15 m and 20 m away, beyond 5.6 m
    obs = w.observe("a")
    assert np.isinf(obs.ranges).all()
    w.add_robot("near", (25.0, 20.0, 0.0))  # 5 m from the east wall
    obs = w.observe("near")
    r, _ = _beam(obs, 0.0)
    assert r == pytest.approx(5.0)
    assert np.isinf(_beam(obs, math.pi / 2)[0])  # north wall 20 m away


def test_other_robot_is_seen():
    w = World({}, seed=0)
    w.add_robot("a", (10.0, 20.0, 0.0))
    w.add_robot("b", (12.0, 20.0, 0.0))
    obs = w.observe("a")
    r, a = _beam(obs, 0.0)
    assert a == pytest.approx(0.0)
    assert r == pytest.approx(2.0 - 0.1, abs=1e-6)  # front of b's disc
    hits = np.isfinite(obs.ranges)
    # only the beams through b's disc see anything: half-angle asin(0.1/2)
    assert np.all(np.abs(obs.range_angles[hits]) <= math.asin(0.1 / 2.0) + 1e-9)
    assert hits.sum() >= 3
    # b looks away from a and sees nothing; a robot behind the scanner's blind spot is not seen
    assert np.isinf(w.observe("b").ranges).all()


def test_range_min_gives_no_return():
    w = World({"laser": {"range_min_m": 0.5}}, seed=0)
    w.add_robot("a", (10.0, 20.0, 0.0))
    w.add_robot("b", (10.3, 20.0, 0.0))
    assert np.isinf(w.observe("a").ranges).all()


def _brute_discs(origin, angles, centres, radius):
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    oc = centres - origin
    proj = d @ oc.T
    gap = radius**2 - ((oc**2).sum(1)[None, :] - proj**2)
    with np.errstate(invalid="ignore"):
        t = proj - np.sqrt(gap)
    return np.where((gap >= 0) & (t >= 0), t, np.inf).min(axis=1)


@pytest.mark.parametrize("fov", [URG_FOV_RAD, 2 * math.pi])
def test_windowed_disc_cast_equals_brute_force(fov):
    """sim.raycast.cast_discs for many robots at once: each robot's beams against every other disc."""
    from sim.raycast import cast_discs
    from sim.sensors import beam_angles

    rng = np.random.default_rng(0)
    angles = beam_angles(683, fov)[0]
    origins = rng.uniform(-3, 3, (40, 2))
    headings = rng.uniform(-10, 10, 40)
    owner, target = np.nonzero(~np.eye(40, dtype=bool))
    far = np.hypot(*(origins[target] - origins[owner]).T) > 0.25  # no robot inside another
    owner, target = owner[far], target[far]
    out = np.full((40, len(angles)), np.inf)
    cast_discs(origins, headings, angles, origins, owner, target, 0.1, 100.0, out)
    for i in range(40):
        others = origins[target[owner == i]]
        want = _brute_discs(origins[i], headings[i] + angles, others, 0.1)
        np.testing.assert_allclose(out[i], want, rtol=1e-12)


def _brute_segments(origin, angles, segs, max_range):
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)[:, None, :]
    a = segs[None, :, :2] - origin
    e = segs[None, :, 2:] - segs[None, :, :2]
    denom = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (a[..., 0] * e[..., 1] - a[..., 1] * e[..., 0]) / denom
        u = (a[..., 0] * d[..., 1] - a[..., 1] * d[..., 0]) / denom
    t = np.where((denom != 0) & (t >= 0) & (u >= 0) & (u <= 1), t, np.inf).min(axis=1)
    return np.where(t <= max_range, t, np.inf)


@pytest.mark.parametrize("fov", [URG_FOV_RAD, 2 * math.pi])
def test_windowed_segment_cast_equals_brute_force(fov):
    """sim.raycast.cast_segments for 60 robots at once against walls and polygons."""
    from sim.arena import Arena
    from sim.raycast import cast_segments
    from sim.sensors import beam_angles

    rng = np.random.default_rng(1)
    polys = [rng.uniform(1, 9, 2) + rng.uniform(-0.8, 0.8, (5, 2)) for _ in range(8)]
    arena = Arena(10.0, 10.0, polys)
    angles = beam_angles(683, fov)[0]
    origins = rng.uniform(0.5, 9.5, (60, 2))
    headings = rng.uniform(-10, 10, 60)
    out = np.full((60, len(angles)), np.inf)
    cast_segments(arena.segments, origins, headings, angles, 5.6, out)
    for i in range(60):
        want = _brute_segments(origins[i], headings[i] + angles, arena.segments, 5.6)
        np.testing.assert_allclose(out[i], want, rtol=1e-9)
    assert np.isinf(out).sum() > 0  # some beams did reach beyond 5.6 m
