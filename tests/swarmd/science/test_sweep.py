import pytest

from swarmd.errors import ConfigError
from swarmd.science.sweep import FULL_SENSORS, FULL_WINDS_MPS, SweepSpec, run_sweep


def test_default_spec_is_the_full_sweep():
    spec = SweepSpec()
    assert len(spec.winds_mps) >= 20 and min(spec.winds_mps) == pytest.approx(0.1) and max(spec.winds_mps) == 15.0
    assert spec.sensors == tuple(range(3, 17)) == FULL_SENSORS
    assert len(spec.stabilities) == 4 and spec.cell_m <= 0.1
    assert spec.winds_mps == FULL_WINDS_MPS


def test_small_sweep_two_workers_matches_one():
    spec = SweepSpec(winds_mps=(0.5, 1.0, 2.0, 4.0), sensors=(3, 5), stabilities=("A-B", "E-F"), region_m=(20.0, 20.0))
    recs2, _ = run_sweep(spec, workers=2, progress=False)
    recs1, _ = run_sweep(spec, workers=1, progress=False)
    assert len(recs2) == 16
    assert [r["spacing_m"] for r in recs1] == [r["spacing_m"] for r in recs2]
    for st in ("A-B", "E-F"):
        sp = [r["spacing_m"] for r in recs2 if r["stability"] == st and r["sensors"] == 5]
        assert sp == sorted(sp, reverse=True)  # higher wind, smaller spacing (paper, Fig 7)


def test_bad_sweep_specs():
    with pytest.raises(ConfigError, match="winds=-1"):
        SweepSpec(winds_mps=(-1.0, 1.0))
    with pytest.raises(ConfigError, match="sensors=1"):
        SweepSpec(sensors=(1, 3))
    with pytest.raises(ConfigError, match="stability"):
        SweepSpec(stabilities=("Z",))
