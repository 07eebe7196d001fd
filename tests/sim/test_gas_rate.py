"""The simulated gas sensor means what the model means: a robot held where eq 2 gives probability P
detects in a share P of its samples, with the world the shipped campaigns run (the model's sensor,
gas.tau_s = 0); and the plume, the coverage model and the report's prediction use one k."""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import binom

from sim.config import WorldConfig
from sim.plumes.gaussian import GaussianPlume
from sim.world import BatchWorld
from swarmd.science.coverage import DEFAULT_K_M3PG
from swarmd.supervisor.plan import configurations, world_overrides
from swarmd.supervisor.spec import load_spec

REPO = Path(__file__).resolve().parents[2]
SPECS = ("paper-4.1.4.toml", "paper-4.2.3.toml")
TARGETS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.35, 0.5, 0.8)
TICKS = 4000


def _spec_world(name: str) -> dict:
    spec = load_spec(REPO / "experiments" / name)
    config = next(c for c in configurations(spec) if c.plume == "gaussian")
    world = world_overrides(spec, config)
    world["laser"] = {"enabled": False}
    return world


def _points_at(plume: GaussianPlume, targets, downwind_m: float) -> np.ndarray:
    """Points `downwind_m` downwind of the source where eq 2 gives each target probability."""
    src = plume.source_xy
    ys = np.linspace(0.0, 4.0, 400001)
    pts = np.column_stack([np.full_like(ys, src[0] + downwind_m), src[1] + ys])
    p = plume.detection_probability(pts)
    return np.array([pts[np.argmin(np.abs(p - t))] for t in targets])


def _held_rates(world: dict, points: np.ndarray, ticks: int) -> np.ndarray:
    """Detection rate of one robot held still at each point (one trial per point)."""
    w = BatchWorld(world, seeds=list(range(1, len(points) + 1)))
    w.reset(options={"poses": {"r00": np.column_stack([points, np.zeros(len(points))])}})
    hits = np.zeros(len(points))
    for _ in range(ticks):
        obs, _info = w.step(None)
        hits += obs["detection"][:, 0]
    return hits / ticks


@pytest.mark.parametrize("name", SPECS)
def test_a_sensor_held_at_model_probability_p_detects_at_rate_p(name):
    world = _spec_world(name)
    cfg = WorldConfig.model_validate(world)
    plume = GaussianPlume.from_config(cfg.plume)
    plume.set_wind(np.array([math.cos(cfg.wind.direction_rad), math.sin(cfg.wind.direction_rad)]) * cfg.wind.speed_mps)
    points = _points_at(plume, TARGETS, 3.0)
    p = plume.detection_probability(points)
    assert np.allclose(p, TARGETS, atol=2e-4)
    rates = _held_rates(world, points, TICKS)
    for target, rate in zip(p, rates):
        lo, hi = binom.ppf([0.0005, 0.9995], TICKS, target) / TICKS  # 99.9 % of what Bernoulli(P) gives
        assert lo <= rate <= hi, (target, rate)


def test_the_old_sensor_did_not():
    """With the first-order element (tau 0.3 s, the `swarm sim` default) the rate is not P: two
    patches in a row are needed below P ~ 0.3 and a detection outlasts its patch above it."""
    world = _spec_world("paper-4.1.4.toml")
    world["gas"] = {"tau_s": 0.3}
    cfg = WorldConfig.model_validate(world)
    plume = GaussianPlume.from_config(cfg.plume)
    plume.set_wind(np.array([cfg.wind.speed_mps, 0.0]))
    points = _points_at(plume, (0.05, 0.5), 3.0)
    low, high = _held_rates(world, points, 2000)
    assert low < 0.03 and high > 0.7


@pytest.mark.parametrize("name", SPECS)
def test_one_k_for_the_plume_and_the_model(name):
    from swarmd.supervisor.expect import prediction

    spec = load_spec(REPO / "experiments" / name)
    for config in configurations(spec):
        cfg = WorldConfig.model_validate(world_overrides(spec, config))
        assert cfg.plume.k == DEFAULT_K_M3PG
        assert cfg.gas.tau_s == 0.0
    config = configurations(spec)[0]
    assert prediction(spec, config).model.k == DEFAULT_K_M3PG
