"""`swarm sim` (a simulated swarm of real agents) and `swarm demo` (the README's main job)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from swarmd.cli.args import int_at_least, positive_float
from swarmd.errors import ConfigError

DEMO_ARGS = ["--robots", "10", "--wind", "5", "--plume", "filament", "--seconds", "120", "--seed", "1"]


def add_sim_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robots", type=int_at_least("--robots", 0), default=10, help="number of agents (default 10)")
    p.add_argument("--wind", type=positive_float("--wind"), default=5.0, help="wind speed, m/s (default 5)")
    p.add_argument("--wind-dir", type=float, default=0.0, help="direction the air moves to, rad CCW from +x (default 0)")
    p.add_argument("--meander", type=float, default=0.0, help="wind direction meander std, rad (default 0)")
    p.add_argument("--plume", default="gaussian", help="gaussian | filament | file:PATH (default gaussian)")
    p.add_argument("--stability", default=None, help="Briggs class A-B|C|D|E-F (default E-F)")
    p.add_argument("--seconds", type=positive_float("--seconds"), default=120.0, help="sim time to run, s (default 120)")
    p.add_argument("--seed", type=int_at_least("--seed", 0), default=1, help="seed of every random stream (default 1)")
    p.add_argument("--out", default="runs/sim", help="output directory (default runs/sim)")
    p.add_argument("--endpoint", default=None, help="Zenoh endpoint to serve, e.g. tcp/127.0.0.1:7447 (default: a free port)")
    p.add_argument("--formation", choices=["line", "hyperball"], default="line")
    p.add_argument("--d1", type=positive_float("--d1"), default=None, help="fixed spacing D1, m (default: the law)")
    p.add_argument("--law", default="eq9", help="spacing law: eq9 | eq8 | PATH.json (default eq9)")
    p.add_argument("--upwind", action="store_true", help="sweep up-wind once the line holds (eq 17, Fig 17)")
    p.add_argument("--map", default=None, help="ROS map_server YAML for the arena (occupancy grid)")
    p.add_argument("--world", default=None, help="world config file (TOML/JSON, docs/world.md); flags override it")
    p.add_argument("--devices", choices=["sim", "emulated"], default="sim",
                   help="sim: the lockstep sim driver (default); emulated: real-time world behind emulated "
                        "Roomba/URG/gas devices on pseudo-terminals, driven through the real hardware drivers")
    p.add_argument("--no-gif", action="store_true", help="skip the animation")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def world_from_args(args) -> dict:
    world: dict = {}
    if args.world:
        from sim.config import WorldConfig

        world = WorldConfig.from_file(args.world).model_dump()
    wind = world.setdefault("wind", {})
    wind["speed_mps"] = args.wind
    wind["direction_rad"] = args.wind_dir
    if args.meander:
        wind["meander_amplitude_rad"] = args.meander
    plume = world.setdefault("plume", {})
    if args.plume in ("gaussian", "filament"):
        plume["model"] = args.plume
    elif args.plume.startswith("file:") and len(args.plume) > 5:
        plume["model"] = "file"
        plume["path"] = args.plume[5:]
    else:
        raise ConfigError("--plume", args.plume, "must be gaussian, filament or file:PATH")
    if args.stability:
        plume["stability"] = args.stability
    if args.map:
        _fit_arena_to_map(world, args.map)
    return world


def _fit_arena_to_map(world: dict, map_path: str) -> None:
    """Size the arena to the map and, unless a world file placed it, put the source upwind on a
    free cell of the centre line."""
    from sim.arena import load_map, resolve_map_path

    try:
        grid = load_map(resolve_map_path(map_path))
    except OSError as exc:
        raise ConfigError("--map", map_path, f"cannot read ({exc.strerror or exc})") from None
    rows, cols = grid.occupied.shape
    w = grid.origin[0] + cols * grid.resolution
    h = grid.origin[1] + rows * grid.resolution
    arena = world.setdefault("arena", {})
    arena["map"] = map_path
    arena.setdefault("width_m", w)
    arena.setdefault("height_m", h)
    plume = world.setdefault("plume", {})
    if "source_xy" not in plume:
        x = 0.15 * w
        for dy in np.linspace(0, 0.4 * h, 41):
            for y in (0.5 * h + dy, 0.5 * h - dy):
                if not grid.occupied_at(np.array([[x, y]]))[0]:
                    plume["source_xy"] = [x, y]
                    return
        raise ConfigError("--map", map_path, "no free cell for the source on the upwind side; give plume.source_xy in --world")


def run_sim(args) -> dict:
    """Run one `swarm sim` and write its outputs; returns summary.json's content."""
    from tqdm import tqdm

    from sim import output
    from sim.launcher import SimSwarm, TrialSetup
    from swarmd.control import ControlParams

    if args.robots < 1:
        raise ConfigError("--robots", args.robots, "must be at least 1")
    if args.wind_dir and not math.isfinite(args.wind_dir):
        raise ConfigError("--wind-dir", args.wind_dir, "must be finite")
    world = world_from_args(args)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("--out", args.out, f"cannot create ({exc.strerror})") from None
    for old in out.glob("snapshot_*.png"):
        old.unlink()

    t0 = time.monotonic()
    swarm = SimSwarm(args.robots, world, law=args.law, seed=args.seed, endpoint=args.endpoint,
                     workdir=out, quiet=args.quiet, devices=args.devices)
    print(f"swarm sim: serving Zenoh on {swarm.endpoint} (swarm id '{swarm.swarm_id}'); "
          f"starting {args.robots} swarmd agents...", flush=True)
    frames: list[dict] = []
    frame_ticks = 20  # one GIF frame per 20 ticks (2 s of sim time at the default dt)
    snap_every = max(1.0, args.seconds / 4)
    next_snap = [0.0]
    with swarm:
        print(f"swarm sim: {args.robots} agents up in {time.monotonic() - t0:.1f} s", flush=True)
        law = swarm.law
        params = ControlParams(formation=args.formation, d1_m=args.d1)
        delta_d = params.delta_d_m(args.wind, law)
        bar = tqdm(total=round(args.seconds, 1), unit="sim-s", disable=args.quiet, file=sys.stderr,
                   bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} sim-s [{elapsed}<{remaining}]")

        def on_tick(w):
            bar.n = round(w.t, 1)
            bar.refresh() if w.tick % 10 == 0 else None
            if w.tick % frame_ticks == 0 or w.tick == 1:
                poses = w.poses()
                pos = [poses[r] for r in w.robot_ids]
                frames.append({"t": w.t, "poses": np.array(pos), "detecting": np.array(w.gas.detected, dtype=bool),
                               "links": output.links_of(pos, delta_d)})
            if w.t + 1e-9 >= next_snap[0]:
                _snapshot(out / f"snapshot_{int(round(w.t)):04d}s.png", w, delta_d)
                next_snap[0] += snap_every

        setup = TrialSetup(seed=args.seed, formation=args.formation, d1_m=args.d1, upwind=args.upwind,
                           seconds=args.seconds)
        outcome = swarm.run_trial(setup, progress=on_tick)
        bar.n = round(outcome["sim_seconds"], 1)
        bar.close()
    w = outcome["world"]
    _snapshot(out / f"snapshot_{int(round(w.t)):04d}s.png", w, delta_d)
    output.write_trajectory(out / "trajectory.csv", outcome["trajectory"])
    output.write_events(out / "events.jsonl", outcome["events"])
    summary = output.summary_of(outcome, args.seed)
    summary["delta_d_m"] = delta_d
    summary["endpoint"] = swarm.endpoint
    summary["plume"] = args.plume
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    output.plot_formation_error(out / "formation_error.png", outcome["formation_error_series"],
                                outcome["time_to_formation_s"])
    if not args.no_gif:
        from sim.render import save_animation

        save_animation(out / "run.gif", frames, w)
    return summary


def _snapshot(path: Path, world, delta_d: float) -> None:
    from sim import output

    poses = world.poses()
    pos = [poses[r] for r in world.robot_ids]
    output.save_swarm_snapshot(path, world, output.links_of(pos, delta_d))


def _print_summary(s: dict, out: str) -> None:
    fd = s["first_detection"]
    fm = s["formation_metrics"] or {}
    print(f"swarm sim: {s['robots']} robots, wind {s['wind']['speed_mps']} m/s, D1 = {s['d1_m']:.3f} m")
    if s["time_to_formation_s"] is not None:
        print(f"  cross-wind line established at t = {s['time_to_formation_s']:.1f} s")
    else:
        print("  cross-wind line not established")
    print(f"  final: along-wind spread {fm.get('along_wind_spread_m', float('nan')):.3f} m, "
          f"mean gap {fm.get('gap_mean_m', float('nan')):.3f} m, gap error {100 * fm.get('gap_rel_error', float('nan')):.1f} %")
    print("  first detection: " + (f"t = {fd['t_s']:.1f} s by {fd['robot']}" if fd else "none"))
    print(f"  collisions {s['collisions']}, dropped messages {s['dropped_messages']}, "
          f"{s['ticks']} ticks in {s['wall_seconds']:.1f} s wall")
    print(f"  outputs in {out}/: summary.json trajectory.csv events.jsonl snapshot_*.png formation_error.png run.gif")


def cmd_sim(args) -> int:
    summary = run_sim(args)
    _print_summary(summary, args.out)
    return 0


def cmd_demo(args) -> int:
    ns = argparse.Namespace(**vars(args))
    parser = argparse.ArgumentParser()
    add_sim_arguments(parser)
    defaults = parser.parse_args(DEMO_ARGS + ["--out", args.out])
    for k, v in vars(defaults).items():
        setattr(ns, k, v)
    ns.quiet = args.quiet
    print("swarm demo: " + " ".join(["swarm sim", *DEMO_ARGS, "--out", args.out]), flush=True)
    summary = run_sim(ns)
    _print_summary(summary, args.out)
    return 0


def register(sub) -> None:
    p = sub.add_parser("sim", help="run a simulated swarm of real swarmd agents (lockstep, over Zenoh)",
                       description="Start the lockstep sim server and N swarmd agent processes on loopback.")
    add_sim_arguments(p)
    p.set_defaults(func=cmd_sim)
    d = sub.add_parser("demo", help="the README's main job: 10 agents, 5 m/s, filament plume, 120 s")
    d.add_argument("--out", default="runs/demo")
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=cmd_demo)
