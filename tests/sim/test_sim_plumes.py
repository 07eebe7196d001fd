import math

import numpy as np
import pytest

from sim.plumes.filament import FilamentPlume
from sim.plumes.frames import load_frames, write_frames
from sim.plumes.gaussian import GaussianPlume
from sim.world import World
from swarmd.errors import ConfigError
from swarmd.science.dispersion import mean_concentration_gpm3


def test_gaussian_mean_is_eq1():
    w = World({"plume": {"stability": "D", "release_gps": 0.02}, "wind": {"speed_mps": 2.0}}, seed=0)
    rng = np.random.default_rng(1)
    xy = np.column_stack([rng.uniform(3.5, 30, 200), rng.uniform(0, 40, 200)])
    got = w.plume.concentration(xy)
    want = mean_concentration_gpm3(xy[:, 0] - 3.0, xy[:, 1] - 20.0, 0.0, 0.02, 2.0, "D")
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # one point by hand: x = 10 m downwind, y = 1 m; Table 1 class D
    sy = 0.16 * 10 * (1 + 0.0004 * 10) ** -0.5
    sz = 0.14 * 10 * (1 + 0.0003 * 10) ** -0.5
    by_hand = 0.02 / (2 * math.pi * 2.0 * sy * sz) * math.exp(-1 / (2 * sy * sy))
    assert w.plume.concentration(np.array([[13.0, 21.0]]))[0] == pytest.approx(by_hand, rel=1e-12)


def test_gaussian_follows_the_wind_direction():
    p = GaussianPlume((10.0, 10.0), stability="E-F")
    p.set_wind(np.array([0.0, 1.0]))  # air moves to +y
    c_north = p.concentration(np.array([[10.0, 15.0]]))[0]
    p.set_wind(np.array([1.0, 0.0]))
    c_east = p.concentration(np.array([[15.0, 10.0]]))[0]
    assert c_north == pytest.approx(c_east) and c_north > 0


def test_no_odour_upwind():
    w = World({"plume": {"model": "gaussian"}}, seed=0)
    w.add_robot("up", (1.5, 20.0, 0.0))  # 1.5 m upwind of the source at (3, 20)
    w.add_robot("down", (8.0, 20.0, 0.0))
    xy = np.column_stack([np.linspace(0.2, 2.99, 50), np.linspace(1, 39, 50)])
    assert (w.plume.concentration(xy) == 0).all()
    for _ in range(200):
        w.step({})
        assert w.observe("up").gas == 0.0 and not w.observe("up").detection
        assert w.observe("up").extra["concentration"] == 0.0
    assert w.observe("down").extra["concentration"] > 0


def test_gaussian_patches_average_to_the_mean():
    p = GaussianPlume((0.0, 0.0), stability="E-F", k=100.0)
    xy = np.array([[20.0, 3.0]] * 40000)  # off-axis, where P = k C < 1
    c = p.concentration(xy[:1])[0]
    assert 0 < 100.0 * c < 1
    u = np.random.default_rng(7).random(len(xy))
    s = p.sample(xy, u)
    assert set(np.unique(s)) == {0.0, 1.0 / 100.0}  # clean air or a patch
    assert s.mean() == pytest.approx(c, rel=0.05)
    assert (p.detection_probability(xy[:1]) == pytest.approx(100.0 * c))


def _filament(seed):
    w = World({"plume": {"model": "filament"}}, seed=seed)
    for _ in range(150):  # 15 s: puffs have travelled ~15 m
        w.step({})
    return w


def test_filament_reaches_downwind_and_is_seeded():
    w = _filament(11)
    assert w.plume.n_puffs == pytest.approx(150, abs=2)  # 10 puffs/s, none has left yet
    xs, ys = np.linspace(0, 30, 121), np.linspace(10, 30, 81)
    g = w.plume.grid(xs, ys)
    downwind = g[:, (xs > 8) & (xs < 16)]
    assert downwind.max() > w.cfg.gas_threshold()
    assert (g[:, xs < 2.5] < 1e-12).all()  # nothing upwind of the source
    pts = np.column_stack([np.full(50, 10.0), np.linspace(10, 30, 50)])
    again = _filament(11)
    np.testing.assert_array_equal(w.plume.concentration(pts), again.plume.concentration(pts))
    np.testing.assert_array_equal(w.plume.pos, again.plume.pos)
    assert not np.array_equal(w.plume.pos, _filament(12).plume.pos)


def test_filament_is_intermittent_and_clean_air_is_zero():
    w = World({"plume": {"model": "filament"}}, seed=3)
    probe = np.array([[13.0, 20.0]])
    series = []
    for _ in range(600):
        w.step({})
        series.append(w.plume.concentration(probe)[0])
    late = np.array(series[200:])
    assert (late == 0).mean() > 0.1 and (late > 0).mean() > 0.1


def test_filament_puff_growth_and_mass():
    p = FilamentPlume((1.0, 1.0), release_gps=0.01, bounds=(0, 100, 0, 100), meander_std_mps=0.0,
                      diffusivity_m2ps=0.0, growth_m2ps=0.02, initial_radius_m=0.1)
    p.reset(np.random.default_rng(0))
    for k in range(1, 11):
        p.step(k * 0.1, 0.1, np.array([1.0, 0.0]))
    assert p.n_puffs == 10 and p.mass == pytest.approx(0.001)
    oldest = np.argmax(p.age)
    assert p._radius2()[oldest] == pytest.approx(0.01 + 0.02 * p.age[oldest])
    # no meander, no diffusion: every puff is on the source line
    np.testing.assert_allclose(p.pos[:, 1], 1.0)


def _frames(tmp_path, wind=True):
    t = np.array([0.0, 1.0, 2.0])
    x = np.linspace(0, 10, 11)
    y = np.linspace(0, 8, 9)
    gx, gy = np.meshgrid(x, y)
    c = np.stack([(gx + gy) * (k + 1) for k in range(3)])
    c[2] = c[0]  # last frame = first, for a seamless loop
    kw = {}
    if wind:
        kw = {"wind_u": np.full(c.shape, 0.7), "wind_v": np.stack([gy * 0 + k for k in range(3)])}
    return write_frames(tmp_path / "plume.npz", t, x, y, c, source_xy=(1.0, 4.0), **kw), c


def test_frames_round_trip_and_interpolate(tmp_path):
    path, c = _frames(tmp_path)
    arrays = load_frames(path)
    np.testing.assert_array_equal(arrays["concentration"], c)
    w = World({"arena": {"width_m": 10.0, "height_m": 8.0},
               "plume": {"model": "file", "path": str(path)}, "wind": {"source": "plume"},
               "laser": {"enabled": False}}, seed=0)
    np.testing.assert_array_equal(w.plume.source_xy, [1.0, 4.0])
    q = np.array([[3.0, 2.0], [3.5, 2.5], [12.0, 2.0]])
    np.testing.assert_allclose(w.plume.concentration(q), [5.0, 6.0, 0.0])  # node, bilinear, outside
    for _ in range(5):
        w.step({})  # t = 0.5: halfway between frames 0 and 1
    np.testing.assert_allclose(w.plume.concentration(q[:1]), [(5.0 + 10.0) / 2])
    np.testing.assert_allclose(w.wind_at(q[:1]), [[0.7, 0.5]])
    w.add_robot("a", (3.0, 2.0, 0.0))
    np.testing.assert_allclose(w.observe("a").wind, [0.7, 0.5])
    for _ in range(20):
        w.step({})  # t = 2.5 loops to 0.5
    np.testing.assert_allclose(w.plume.concentration(q[:1]), [7.5])


def test_frames_clamp_and_hold(tmp_path):
    path, _ = _frames(tmp_path, wind=False)
    w = World({"arena": {"width_m": 10.0, "height_m": 8.0},
               "plume": {"model": "file", "path": str(path), "end": "clamp", "time_interp": "hold"}}, seed=0)
    for _ in range(5):
        w.step({})
    assert w.plume.concentration(np.array([[3.0, 2.0]]))[0] == pytest.approx(5.0)  # held frame 0
    for _ in range(30):
        w.step({})
    assert w.plume.concentration(np.array([[3.0, 2.0]]))[0] == pytest.approx(5.0)  # clamped frame 2
    with pytest.raises(ConfigError) as info:
        World({"plume": {"model": "file", "path": str(path)}, "wind": {"source": "plume"}}, seed=0)
    assert info.value.field == "wind.source"


def test_bad_frames_are_named(tmp_path):
    x, y, t = np.linspace(0, 1, 3), np.linspace(0, 1, 4), np.array([0.0, 1.0])
    with pytest.raises(ConfigError) as info:
        write_frames(tmp_path / "a.npz", t, x, y, np.zeros((2, 3, 4)))
    assert info.value.field == "frames.concentration"
    with pytest.raises(ConfigError) as info:
        write_frames(tmp_path / "a.npz", t, x[::-1], y, np.zeros((2, 4, 3)))
    assert info.value.field == "frames.x"
    with pytest.raises(ConfigError) as info:
        write_frames(tmp_path / "a.npz", t, x, y, np.zeros((2, 4, 3)), wind_u=np.zeros((2, 4, 3)))
    assert info.value.field == "frames.wind_v"
    np.savez(tmp_path / "b.npz", t=t, x=x, y=y)
    with pytest.raises(ConfigError) as info:
        load_frames(tmp_path / "b.npz")
    assert info.value.field == "frames.concentration"
    (tmp_path / "c.npz").write_bytes(b"not a zip")
    with pytest.raises(ConfigError) as info:
        World({"plume": {"model": "file", "path": str(tmp_path / "c.npz")}}, seed=0)
    assert info.value.field == "plume.path"
