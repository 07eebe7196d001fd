"""Wilson score intervals against published values (Newcombe 1998, Stat. Med. 17:857, Table I, method 3)."""

import pytest

from swarmd.supervisor.stats import wilson_interval


@pytest.mark.parametrize(
    "k, n, lo, hi",
    [
        (81, 263, 0.2553, 0.3662),
        (15, 148, 0.0624, 0.1605),
        (0, 20, 0.0, 0.1611),
        (1, 29, 0.0061, 0.1718),
        (29, 29, 0.8830, 1.0),
        (0, 10, 0.0, 0.2775),
    ],
)
def test_known_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got[0] == pytest.approx(lo, abs=6e-5)
    assert got[1] == pytest.approx(hi, abs=6e-5)


def test_symmetry_and_edges():
    lo, hi = wilson_interval(7, 20)
    lo2, hi2 = wilson_interval(13, 20)
    assert lo == pytest.approx(1 - hi2) and hi == pytest.approx(1 - lo2)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    assert wilson_interval(10, 20, 0.99)[0] < wilson_interval(10, 20, 0.95)[0]
    for bad in [(3, 2), (-1, 5), (1, -1)]:
        with pytest.raises(ValueError):
            wilson_interval(*bad)
