"""ControlParams: defaults of section 4.1.3, D1/D2/Delta_d from the law, and validation that names the field."""

import json
import math

import pytest

from swarmd.control import ControlParams, Controller
from swarmd.errors import ConfigError
from swarmd.law import EQ9, SpacingLaw, resolve_law


def eq9(u):
    return 2.28 * math.exp(-2.3 * u) - 0.03 * u + 0.52


def test_defaults_follow_section_4_1_3():
    p = ControlParams()
    assert (p.mu1, p.mu2, p.mu3) == (2.0, 1.0, 1.0)
    assert (p.eta, p.lam, p.c1, p.v_max_mps) == (0.2, 0.1, 1.0, 0.1)
    assert p.n_obs % 2 == 0
    assert p.formation == "line" and p.upwind is False  # eq 17 off in the evaluation runs
    assert p.obstacle_per_beam is True and p.obstacle_influence_m == 0.15


def test_paper_distances_at_5_mps():
    # Section 4.1.3: U = 5 m/s gives D1 = 0.37 m, and the paper used Delta_d = 1 m.
    d1, d2, dd = ControlParams().distances(5.0, EQ9)
    assert d1 == pytest.approx(eq9(5.0)) and d1 == pytest.approx(0.370, abs=5e-4)
    assert d2 == pytest.approx(1.5 * d1)
    assert dd == pytest.approx(1.0)


def test_delta_d_grows_with_d1_at_low_wind():
    d1, d2, dd = ControlParams().distances(0.5, EQ9)
    assert d1 == pytest.approx(eq9(0.5))  # 1.215 m
    assert dd == pytest.approx(2.5 * d1) and d2 < dd


def test_wind_is_clamped_to_the_laws_fitted_range():
    p = ControlParams()
    assert p.d1_m(0.0) == pytest.approx(eq9(0.1))
    assert p.d1_m(40.0) == pytest.approx(eq9(15.0))  # eq 9 would go negative at 40 m/s


def test_default_constraint_holds_over_the_whole_law_range():
    # 0 < D1 < D2 < Delta_d at both ends of eq 9's fitted range (0.1 .. 15 m/s) and between.
    p = ControlParams()
    p.check_law(EQ9)
    for u in [0.1, 0.3, 0.5, 1.0, 2.0, 5.0, 10.0, 15.0]:
        d1, d2, dd = p.distances(u, EQ9)
        assert 0 < d1 < d2 < dd, (u, d1, d2, dd)


def test_fixed_d1_overrides_the_law():
    p = ControlParams(d1_m=1.0)
    assert p.distances(0.2, EQ9) == (1.0, 1.5, 2.5)
    assert p.d1_fixed_m == 1.0


def _field(exc_info):
    return exc_info.value.field


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"d2_factor": 2.0}, "d2_factor"),  # section 3.1: D1 < D2 < 2 D1
        ({"d2_factor": 2.5}, "d2_factor"),
        ({"d2_factor": 1.0}, "d2_factor"),
        ({"n_obs": 3}, "n_obs"),  # eq 16: n even
        ({"n_obs": 1}, "n_obs"),
        ({"n_obs": 0}, "n_obs"),
        ({"mu1": 0.0}, "mu1"),
        ({"mu2": -1.0}, "mu2"),
        ({"eta": float("nan")}, "eta"),
        ({"v_max_mps": float("inf")}, "v_max_mps"),
        ({"lam": "0.1"}, "lam"),  # strict: no string coercion
        ({"formation": "circle"}, "formation"),
        ({"d1_m": 0.0}, "d1_m"),
        ({"bogus": 1}, "bogus"),
        # Delta_d too small for a fixed D1: D2 = 0.75 >= Delta_d = max(0.6, 1.0 * 0.5)
        ({"d1_m": 0.5, "delta_d_m": 0.6, "delta_d_factor": 1.0}, "delta_d_m"),
    ],
)
def test_validation_names_the_field(kwargs, field):
    with pytest.raises(ConfigError) as e:
        ControlParams(**kwargs)
    assert _field(e) == field
    assert str(e.value).startswith(f"{field}=")


def test_delta_d_too_small_message_gives_the_numbers():
    with pytest.raises(ConfigError) as e:
        ControlParams(d1_m=0.5, delta_d_m=0.6, delta_d_factor=1.0)
    assert e.value.value == 0.6
    assert "D2=0.750" in e.value.reason and "Delta_d=0.600" in e.value.reason


def test_delta_d_too_small_for_the_law_is_caught_when_the_controller_is_built():
    # delta_d_factor 1.2 < d2_factor 1.5: at 0.1 m/s D1 = 2.33 m, D2 = 3.49 m > Delta_d = 2.79 m.
    p = ControlParams(delta_d_factor=1.2)
    with pytest.raises(ConfigError) as e:
        Controller(p, EQ9)
    assert e.value.field == "delta_d_m"
    assert "eq9" in e.value.reason


def test_a_law_file_is_checked_too(tmp_path):
    # A fitted law with large spacings (D1 up to 4.6 m at low wind) and a fixed 1 m Delta_d only.
    law = SpacingLaw(a=4.0, b=1.0, c=0.0, d=0.5, source="wide")
    path = tmp_path / "law.json"
    law.save(path)
    loaded = resolve_law(str(path))
    assert json.loads(path.read_text())["schema"] == "swarmd.spacing-law/1"
    with pytest.raises(ConfigError) as e:
        ControlParams(delta_d_factor=1.0).check_law(loaded)
    assert e.value.field == "delta_d_m"
    ControlParams().check_law(loaded)  # the default factor 2.5 > 1.5 keeps D2 < Delta_d


def test_from_dict_prefixes_the_origin():
    with pytest.raises(ConfigError) as e:
        ControlParams.from_dict({"n_obs": 3})
    assert e.value.field == "control.n_obs"
    with pytest.raises(ConfigError) as e:
        ControlParams.from_dict({"d1_m": 0.5, "delta_d_m": 0.6, "delta_d_factor": 1.0}, origin="trial.control")
    assert e.value.field == "trial.control.delta_d_m"
    with pytest.raises(ConfigError) as e:
        ControlParams.from_dict([1, 2])
    assert e.value.field == "control"
    assert ControlParams.from_dict(None) == ControlParams()
    assert ControlParams.from_dict({"d1_m": 0.7, "delta_d_m": 2.0}).distances(1.0) == pytest.approx((0.7, 1.05, 2.0))


def test_controller_rejects_bad_arguments():
    with pytest.raises(ConfigError) as e:
        Controller({"mu1": 2}, EQ9)
    assert e.value.field == "params"
    from swarmd.driver import Observation
    import numpy as np

    ctrl = Controller(ControlParams(), EQ9)
    obs = Observation(t=0.0, pose=np.array([0.0, 0.0, 0.0]), velocity=np.zeros(2), wind=np.array([1.0, 0.0]),
                      gas=0.0, detection=False, ranges=np.zeros(0), range_angles=np.zeros(0))
    for dt in (0.0, -0.1, float("nan"), "0.1"):
        with pytest.raises(ConfigError) as e:
            ctrl.step(obs, None, dt)
        assert e.value.field == "dt"
    bad = Observation(t=0.0, pose=np.array([0.0, float("nan"), 0.0]), velocity=np.zeros(2), wind=np.array([1.0, 0.0]),
                      gas=0.0, detection=False, ranges=np.zeros(0), range_angles=np.zeros(0))
    with pytest.raises(ConfigError) as e:
        ctrl.step(bad, None, 0.1)
    assert e.value.field == "obs.pose"
    with pytest.raises(ConfigError) as e:
        ctrl.step(obs, np.zeros((2, 3)), 0.1)
    assert e.value.field == "neighbours"
