import math

import numpy as np
import pytest

from sim.plumes.frames import write_frames
from sim.sensors import GasSensors
from sim.world import World


def _uniform_field_world(tmp_path, value, **over):
    x, y = np.linspace(0, 10, 3), np.linspace(0, 10, 3)
    path = write_frames(tmp_path / "flat.npz", [0.0], x, y, np.full((1, 3, 3), value), source_xy=(1.0, 5.0))
    cfg = {"arena": {"width_m": 10.0, "height_m": 10.0}, "plume": {"model": "file", "path": str(path)},
           "laser": {"enabled": False}}
    for section, values in over.items():
        cfg[section] = values
    return World(cfg, seed=0)


def test_gas_first_order_time_constant(tmp_path):
    w = _uniform_field_world(tmp_path, 1.0, gas={"tau_s": 1.0, "threshold": 0.5})
    w.add_robot("a", (5.0, 5.0, 0.0))
    assert w.observe("a").gas == 0.0  # switched on in clean air
    readings = []
    for _ in range(30):
        w.step({})
        readings.append(w.observe("a").gas)
    # a step input reaches 1 - 1/e after one time constant (10 ticks of 0.1 s), 1 - e^-3 after three
    assert readings[9] == pytest.approx(1 - math.exp(-1), rel=1e-12)
    assert readings[29] == pytest.approx(1 - math.exp(-3), rel=1e-12)
    detections = [r > 0.5 for r in readings]
    assert detections.index(True) == 6  # 1 - e^-0.7 = 0.503 is the first reading above 0.5
    assert w.observe("a").extra["concentration"] == 1.0


def test_gas_detection_hysteresis():
    g = GasSensors(tau_s=0.0, noise_std=0.0, threshold=1.0, release_level=0.6)
    g.insert(0)
    seen = []
    for c in (0.5, 1.1, 0.9, 0.7, 0.59, 0.9, 1.01):
        g.update(np.array([c]), 0.1, np.zeros(1))
        seen.append(bool(g.detected[0]))
    assert seen == [False, True, True, True, False, False, True]


def test_noise_is_applied_and_seeded(tmp_path):
    over = dict(gas={"tau_s": 0.0, "noise_std": 0.1}, anemometer={"noise_std_mps": 0.2},
                pose={"noise_std_m": 0.01, "noise_std_rad": 0.02})
    runs = []
    for _ in range(2):
        w = _uniform_field_world(tmp_path, 1.0, **over)
        w.add_robot("a", (5.0, 5.0, 0.0))
        obs = []
        for _ in range(300):
            w.step({})
            obs.append(w.observe("a"))
        runs.append(obs)
    gas = np.array([o.gas for o in runs[0]])
    wind = np.array([o.wind for o in runs[0]])
    pose = np.array([o.pose for o in runs[0]])
    assert gas.std() == pytest.approx(0.1, rel=0.2) and gas.mean() == pytest.approx(1.0, abs=0.03)
    assert wind[:, 0].mean() == pytest.approx(1.0, abs=0.05) and wind[:, 1].std() == pytest.approx(0.2, rel=0.2)
    assert pose[:, 0].std() == pytest.approx(0.01, rel=0.2) and pose[:, 2].std() == pytest.approx(0.02, rel=0.2)
    np.testing.assert_array_equal(gas, [o.gas for o in runs[1]])


def test_wind_meander_is_slow_and_bounded():
    w = World({"wind": {"meander_amplitude_rad": 0.3, "meander_tau_s": 10.0}}, seed=4)
    dirs = []
    for _ in range(3000):
        w.step({})
        dirs.append(math.atan2(*w.wind_at(np.zeros((1, 2)))[0][::-1]))
    dirs = np.array(dirs)
    assert dirs.std() == pytest.approx(0.3, rel=0.4)
    assert np.abs(np.diff(dirs)).max() < 0.02  # smooth: no jumps from tick to tick
    np.testing.assert_allclose(np.hypot(*w.wind_at(np.zeros((1, 2)))[0]), 1.0)
