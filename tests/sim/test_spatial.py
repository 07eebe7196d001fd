"""The spatial index (sim/spatial.py): close_pairs against brute force, on both of its paths, and
the Verlet-list cache against close_pairs while the points move."""

import numpy as np
import pytest

from sim.spatial import DENSE_MAX, PairCache, close_pairs, directed


def _brute(pts, groups, radius):
    d2 = ((pts[:, None, :] - pts[None, :, :]) ** 2).sum(-1)
    m = (d2 <= radius * radius) & (groups[:, None] == groups[None, :]) & np.triu(np.ones(len(pts), bool), 1)
    m &= np.all(np.isfinite(pts), 1)[:, None] & np.all(np.isfinite(pts), 1)[None, :]
    return np.nonzero(m)


@pytest.mark.parametrize("per_group, groups", [(10, 7), (DENSE_MAX + 30, 3), (400, 1)])
def test_close_pairs_equals_brute_force(per_group, groups):
    rng = np.random.default_rng(per_group)
    pts = rng.uniform(0, 0.6 * np.sqrt(per_group), (per_group * groups, 2))
    pts[5] = np.nan  # never close to anything
    g = np.repeat(np.arange(groups), per_group)
    i, j = close_pairs(pts, g, 0.7)
    bi, bj = _brute(pts, g, 0.7)
    assert np.array_equal(i, bi) and np.array_equal(j, bj) and len(i) > 0


def test_pair_cache_is_always_close_pairs():
    rng = np.random.default_rng(3)
    pts = rng.uniform(0, 8, (300, 2))
    g = np.repeat(np.arange(3), 100)
    cache = PairCache(skin=0.2)
    for tick in range(60):
        pts = pts + rng.normal(0, 0.02, pts.shape)  # a little each tick
        radius = 0.6 + 0.1 * np.sin(tick / 5)  # the range changes too (the wind does)
        i, j = cache.pairs(pts, g, radius)
        ei, ej = close_pairs(pts, g, radius)
        assert np.array_equal(i, ei) and np.array_equal(j, ej)
        a, b = cache.edges(pts, g, radius)
        da, db = directed(ei, ej, len(pts))
        assert np.array_equal(a, da) and np.array_equal(b, db)
    assert 1 < cache.rebuilds < 60  # reused between rebuilds
    # a jump (a new release) is noticed
    pts[0] += 50.0
    assert np.array_equal(cache.pairs(pts, g, 0.6)[0], close_pairs(pts, g, 0.6)[0])
