"""From a campaign spec to the list of trials: configurations x repetitions, each with its seed.

A trial's seed comes from numpy's SeedSequence fed the master seed and a spawn key made of the
configuration key (hashed) and the repetition index. It depends on nothing else (not on the order
trials run in, nor on how many ran before a crash), so a resumed campaign re-runs a trial with the
seed it was planned with, and adding repetitions later keeps the seeds of the earlier ones.
"""

from __future__ import annotations

import hashlib
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from swarmd.config import deep_merge
from swarmd.law import resolve_law
from swarmd.supervisor.spec import CampaignSpec

SEED_BITS = 63  # fits SQLite's signed 64-bit INTEGER


def _key_words(text: str) -> tuple[int, ...]:
    digest = hashlib.sha256(text.encode("utf-8")).digest()[:16]
    return tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))


def trial_seed(master_seed: int, seed_key: str, repetition: int) -> int:
    """A 63-bit seed for repetition `repetition` of the configuration named `seed_key`."""
    if repetition < 0:
        raise ValueError("repetition must be >= 0")
    seq = np.random.SeedSequence(entropy=int(master_seed), spawn_key=(*_key_words(seed_key), int(repetition)))
    lo, hi = (int(w) for w in seq.generate_state(2, dtype=np.uint32))
    return ((hi << 32) | lo) & ((1 << SEED_BITS) - 1)


def _fmt(x: float) -> str:
    return f"{x:g}"


@dataclass(frozen=True)
class Configuration:
    """One point of the sweep."""

    plume: str
    wind_mps: float
    robots: int
    formation: str
    d1_spec: float | str  # a number (m) or "law"
    d1_m: float  # resolved D1 (m): the law's value at wind_mps when d1_spec == "law"

    @property
    def key(self) -> str:
        d1 = "law" if self.d1_spec == "law" else _fmt(float(self.d1_spec))
        return f"{self.plume}/U{_fmt(self.wind_mps)}/N{self.robots}/{self.formation}/D1={d1}"

    @property
    def scenario_key(self) -> str:
        """What the world and release draw depend on (the key used by paired seeding)."""
        return f"{self.plume}/U{_fmt(self.wind_mps)}/N{self.robots}"

    @property
    def is_law(self) -> bool:
        return self.d1_spec == "law"

    @property
    def controller_d1(self) -> float | None:
        """D1 handed to the agents: None means "use the spacing law" (eq 14)."""
        return None if self.is_law else float(self.d1_spec)


@dataclass(frozen=True)
class PlannedTrial:
    config: Configuration
    repetition: int
    seed: int
    params: dict = field(default_factory=dict, compare=False)


def world_overrides(spec: CampaignSpec, config: Configuration) -> dict:
    """The simulator WorldConfig overrides of one configuration (docs/world.md fields)."""
    arena: dict = {"width_m": spec.arena.width_m, "height_m": spec.arena.height_m}
    if spec.arena.map:
        arena["map"] = spec.arena.map
    if spec.arena.obstacles:
        arena["obstacles"] = [[list(v) for v in poly] for poly in spec.arena.obstacles]
    plume: dict = {
        "model": config.plume,
        "source_xy": list(spec.source.xy),
        "release_gps": spec.source.release_gps,
        "stability": spec.wind.stability,
    }
    if config.plume == "file":
        plume["path"] = spec.plume.path
    world = {
        "arena": arena,
        "wind": {"speed_mps": config.wind_mps, "direction_rad": spec.wind.direction_rad},
        "plume": plume,
    }
    return deep_merge(world, spec.world)


def configurations(spec: CampaignSpec) -> list[Configuration]:
    """Every configuration of the sweep, in a fixed order (plume, wind, robots, formation, D1)."""
    law = resolve_law(spec.swarm.law)
    out = []
    for plume, wind, robots, formation, d1 in itertools.product(
        spec.plume.models, spec.wind.speeds_mps, spec.swarm.robots, spec.swarm.formations, spec.swarm.d1_m
    ):
        resolved = law.d1(min(max(wind, law.wind_min_mps), law.wind_max_mps)) if d1 == "law" else float(d1)
        out.append(Configuration(plume, float(wind), int(robots), formation, d1, float(resolved)))
    return out


def trial_params(spec: CampaignSpec, config: Configuration) -> dict:
    """Everything a runner needs for one trial of `config` besides the seed (stored with the trial)."""
    r = spec.swarm.release_region
    return {
        "world": world_overrides(spec, config),
        "formation": config.formation,
        "d1_m": config.controller_d1,
        "d1_resolved_m": config.d1_m,
        "law": spec.swarm.law,
        "control": dict(spec.swarm.control),
        "formation_control": spec.swarm.control_for(config.formation),
        "release_region": list(r.as_tuple()) if r is not None else None,
        "time_limit_s": spec.trial.time_limit_s,
        "max_formation_s": spec.trial.max_formation_s,
        "established": spec.trial.established.model_dump(),
        "record_trajectory": spec.trial.record_trajectory,
        "trajectory_stride": spec.trial.trajectory_stride,
        "rule": spec.trial.success,
        "s_th": spec.trial.s_th,
    }


def _release_rng(seed: int) -> np.random.Generator:
    """The planner's own stream of a trial seed (independent of the simulator's use of it)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0x52454C,)))


def release_rect(spec: CampaignSpec, seed: int) -> list[float]:
    """The rectangle the robots of one trial start in: the whole release region, or a box of side
    release_box_m placed uniformly inside it, or (swarm.source_region) a box placed so that the
    source lies at an offset drawn uniformly in the source region; drawn by a generator seeded from
    the trial seed (a stream of its own)."""
    box = spec.swarm.release_box_m
    if spec.swarm.source_region is not None:
        (cx, cy), _offset = source_placement(spec, seed)
        return [cx - box / 2, cx + box / 2, cy - box / 2, cy + box / 2]
    r = spec.swarm.release_region
    if box is None:
        return list(r.as_tuple())
    rng = _release_rng(seed)
    x0 = float(rng.uniform(r.xmin, r.xmax - box))
    y0 = float(rng.uniform(r.ymin, r.ymax - box))
    return [x0, x0 + box, y0, y0 + box]


def source_placement(spec: CampaignSpec, seed: int) -> tuple[tuple[float, float], list[float]]:
    """(centre of the release box (world), the source's offset from it [upwind, across] (m)) of
    one trial, with swarm.source_region."""
    sr = spec.swarm.source_region
    rng = _release_rng(seed)
    d = float(rng.uniform(*sr.upwind_m))
    c = float(rng.uniform(*sr.crosswind_m))
    th = spec.wind.direction_rad
    e = (math.cos(th), math.sin(th))
    sx, sy = spec.source.xy
    return (sx + d * e[0] + c * e[1], sy + d * e[1] - c * e[0]), [d, c]


def virtual_sources(spec: CampaignSpec, config: Configuration, anchor) -> dict | None:
    """The virtual sources a trial's formation is scored against (sim/trial.py): the source region
    around the release point, where the plume is the stateless Gaussian one under a steady wind."""
    sr = spec.swarm.source_region
    if sr is None or spec.trial.virtual_spacing_m <= 0 or config.plume != "gaussian" or spec.mode != "sim":
        return None
    meander = (spec.world.get("wind") or {}).get("meander_amplitude_rad", 0.0) if isinstance(spec.world, dict) else 0.0
    if meander:
        return None
    return {"anchor": [float(anchor[0]), float(anchor[1])], "upwind_m": list(sr.upwind_m),
            "crosswind_m": list(sr.crosswind_m), "spacing_m": spec.trial.virtual_spacing_m}


def plan_trials(spec: CampaignSpec) -> list[PlannedTrial]:
    """configurations x repetitions, configuration-major (all repetitions of one, then the next)."""
    trials = []
    for config in configurations(spec):
        key = config.key if spec.seeding == "per-configuration" else config.scenario_key
        params = trial_params(spec, config)
        for rep in range(spec.repetitions):
            seed = trial_seed(spec.master_seed, key, rep)
            rect = release_rect(spec, seed)
            extra: dict = {"release_region": rect}
            if spec.swarm.source_region is not None:
                anchor, offset = source_placement(spec, seed)
                extra["source_offset_planned_m"] = offset
                extra["virtual_sources"] = virtual_sources(spec, config, anchor)
            trials.append(PlannedTrial(config, rep, seed, dict(params, **extra)))
    return trials
