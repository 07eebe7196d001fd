"""A pure-numpy swarm simulation for the control-law tests: no Zenoh, no sim server.

Each step every robot gets its eq 15 (or hyperball) force from `swarm_formation_forces`, turns it
into a command with `motion_step` (eqs 19-21) and moves as a unicycle (Euler step). No obstacles
and no goal force, so only the robot-to-robot law is exercised.

Run it directly for convergence statistics over many seeds (not a test, takes ~1 min):

    .venv/bin/python -m tests.control.swarm_sim --robots 10 --seeds 50 --depth 1.0
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

from swarmd.control import ControlParams, formation_error, motion_step, swarm_formation_forces
from swarmd.law import EQ9, SpacingLaw


@dataclass
class SwarmRun:
    positions: np.ndarray  # (N, 2) final positions
    headings: np.ndarray  # (N,) final headings
    d1_m: float
    wind: np.ndarray  # (2,) the common wind
    max_speed: float  # largest |v| commanded during the run (m/s)
    max_turn: float  # largest |omega| commanded during the run (rad/s)
    min_distance_m: float  # closest any two robots came during the run
    time_to_line_s: float | None  # first time the swarm was a line (spread, gaps within 10 %)

    def metrics(self) -> dict:
        return formation_error(self.positions, self.wind, self.d1_m)


def release(n: int, rng: np.random.Generator, depth_m: float, width_m: float, min_sep_m: float = 0.3) -> np.ndarray:
    """n positions uniformly in a depth x width rectangle (along x x along y), min_sep_m apart."""
    pos: list[np.ndarray] = []
    tries = 0
    while len(pos) < n:
        tries += 1
        if tries > 100_000:
            raise RuntimeError(f"cannot place {n} robots {min_sep_m} m apart in {depth_m} x {width_m} m")
        c = rng.uniform((0.0, 0.0), (depth_m, width_m))
        if all(np.hypot(*(c - q)) >= min_sep_m for q in pos):
            pos.append(c)
    return np.array(pos)


def simulate(
    positions: np.ndarray,
    headings: np.ndarray,
    wind=(5.0, 0.0),
    params: ControlParams | None = None,
    law: SpacingLaw = EQ9,
    seconds: float = 120.0,
    dt: float = 0.1,
    line_tol: float = 0.1,
) -> SwarmRun:
    """Integrate the swarm for `seconds` of simulated time under a uniform wind."""
    p = params or ControlParams()
    pos = np.array(positions, dtype=float)
    theta = np.array(headings, dtype=float)
    wind = np.asarray(wind, dtype=float)
    d1 = p.d1_m(float(np.hypot(*wind)), law)
    v_mem = np.zeros_like(pos)
    max_speed = max_turn = 0.0
    min_dist = np.inf
    t_line = None
    iu = np.triu_indices(len(pos), 1)
    for k in range(int(round(seconds / dt))):
        force = swarm_formation_forces(pos, wind, p, law)
        v_fwd, omega, _theta_d, _v_des, v_mem = motion_step(v_mem, force, theta, dt, p)
        max_speed = max(max_speed, float(np.abs(v_fwd).max()))
        max_turn = max(max_turn, float(np.abs(omega).max()))
        pos = pos + dt * v_fwd[:, None] * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
        theta = theta + dt * omega
        dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)[iu]
        min_dist = min(min_dist, float(dist.min()))
        if t_line is None and k % 10 == 9:
            m = formation_error(pos, wind, d1)
            if m["along_wind_spread_m"] <= line_tol * d1 and m["gap_max_rel_error"] <= line_tol:
                t_line = (k + 1) * dt
    return SwarmRun(pos, theta, d1, wind, max_speed, max_turn, min_dist, t_line)


def random_run(n: int, seed: int, depth_m: float, width_m: float, **kw) -> SwarmRun:
    rng = np.random.default_rng(seed)
    pos = release(n, rng, depth_m, width_m)
    theta = rng.uniform(-np.pi, np.pi, n)
    return simulate(pos, theta, **kw)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--depth", type=float, default=1.0, help="release depth along the wind (m)")
    ap.add_argument("--width", type=float, default=None, help="release width across it (m); default: depth")
    ap.add_argument("--wind", type=float, default=5.0, help="wind speed (m/s), along +x")
    ap.add_argument("--seconds", type=float, default=200.0)
    ap.add_argument("--formation", choices=("line", "hyperball"), default="line")
    ap.add_argument("--x-reach", choices=("d2", "delta_d"), default="delta_d", help="where eq 13 ends")
    a = ap.parse_args()
    from tqdm import tqdm

    params = ControlParams(formation=a.formation, x_reach=a.x_reach)
    width = a.width if a.width is not None else a.depth
    times, fails = [], []
    for seed in tqdm(range(a.seeds), desc=f"{a.robots} robots"):
        run = random_run(a.robots, seed, a.depth, width, wind=(a.wind, 0.0), params=params, seconds=a.seconds)
        if run.time_to_line_s is None:
            fails.append(seed)
        else:
            times.append(run.time_to_line_s)
    d1 = params.d1_m(a.wind)
    print(f"{a.formation} (x_reach={a.x_reach}), {a.robots} robots, U={a.wind} m/s (D1={d1:.3f} m, D2={params.d2_factor * d1:.3f} m), "
          f"release {a.depth} x {width} m, {a.seconds:.0f} s: line in {len(times)}/{a.seeds} seeds")
    if times:
        print(f"  time to line (s): median {np.median(times):.1f}, max {max(times):.1f}")
    if fails:
        print(f"  no line: seeds {fails}")


if __name__ == "__main__":
    main()
