"""`swarm sim` (a simulated swarm, on either engine) and `swarm demo` (the README's main job).

Engines (ARCHITECTURE.md, "one brain, two engines"):
* processes (default): the sim server and one real swarmd agent process per robot over Zenoh,
  the system that runs on robot laptops; `--devices emulated` runs the agents on the real
  hardware drivers against pty device emulators;
* batch: the world and every robot's brain stepped as arrays in one process (thousands of
  robots), the same brain and world code, no Zenoh.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from swarmd.cli.args import direction_arg, finite_float, int_at_least, positive_float
from swarmd.errors import ConfigError

DEMO_ARGS = ["--robots", "10", "--wind", "5", "--plume", "filament", "--seconds", "120", "--seed", "1"]
ENGINES = ("processes", "batch")

#: world flags and the value each takes when neither the flag nor a --world file sets it
WORLD_FLAG_DEFAULTS = {"wind": 5.0, "wind_dir": 0.0, "meander": 0.0, "plume": "gaussian", "stability": None,
                       "laser_beams": None}


def add_sim_arguments(p: argparse.ArgumentParser) -> None:
    from swarmd.control import formations

    p.add_argument("--robots", type=int_at_least("--robots", 1), default=10, help="number of robots (default 10)")
    p.add_argument("--engine", choices=ENGINES, default="processes",
                   help="processes: one swarmd agent process per robot over Zenoh (default; the real system); "
                        "batch: every robot's brain and the world as arrays in one process (large swarms)")
    p.add_argument("--wind", type=positive_float("--wind"), default=None, help="wind speed, m/s (default 5)")
    p.add_argument("--wind-dir", type=direction_arg("--wind-dir"), default=None,
                   help="direction the air moves to, rad CCW from +x (default 0; '90deg' also works)")
    p.add_argument("--meander", type=finite_float("--meander"), default=None,
                   help="wind direction meander std, rad (default 0)")
    p.add_argument("--plume", default=None, help="gaussian | filament | file:PATH (default gaussian)")
    p.add_argument("--stability", default=None, help="Briggs class A-B|C|D|E-F (default E-F)")
    p.add_argument("--laser-beams", type=int_at_least("--laser-beams", 1), default=None,
                   help="beams of the simulated laser (default 683, the URG-04LX)")
    p.add_argument("--seconds", type=positive_float("--seconds"), default=120.0, help="sim time to run, s (default 120)")
    p.add_argument("--seed", type=int_at_least("--seed", 0), default=1, help="seed of every random stream (default 1)")
    p.add_argument("--out", default="runs/sim", help="output directory (default runs/sim)")
    p.add_argument("--swarm", default=None, help="swarm id on Zenoh (default: sim<pid>)")
    p.add_argument("--endpoint", default=None, help="Zenoh endpoint to serve, e.g. tcp/127.0.0.1:7447 (default: a free port)")
    p.add_argument("--realtime", action="store_true",
                   help="pace the lockstep clock to the wall clock (for watching a run live)")
    p.add_argument("--formation", choices=list(formations.names()), default="line")
    p.add_argument("--d1", type=positive_float("--d1"), default=None, help="fixed spacing D1, m (default: the law)")
    p.add_argument("--law", default="eq9", help="spacing law: eq9 | eq8 | PATH.json (default eq9)")
    p.add_argument("--upwind", action="store_true", help="sweep up-wind once the line holds (eq 17, Fig 17)")
    p.add_argument("--map", default=None, help="ROS map_server YAML for the arena (occupancy grid)")
    p.add_argument("--world", default=None,
                   help="world config file (TOML/JSON, docs/world.md); flags given explicitly override it")
    p.add_argument("--devices", choices=["sim", "emulated"], default="sim",
                   help="sim: the lockstep sim driver (default); emulated: real-time world behind emulated "
                        "Roomba/URG/gas devices on pseudo-terminals, driven through the real hardware drivers")
    p.add_argument("--agents-per-process", default="auto",
                   help="processes engine: agents sharing one process (default auto: two processes per core)")
    p.add_argument("--mcap", default=None, metavar="FILE",
                   help="also record the run in MCAP (Foxglove schemas: poses, scans, gas, wind, events)")
    p.add_argument("--no-gif", action="store_true", help="skip the animation")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def world_from_args(args) -> dict:
    """The world of a run: the --world file, then every flag given explicitly, then the flags'
    defaults for what neither set."""
    world: dict = {}
    if args.world:
        world = _raw_world_file(args.world)  # validated: a bad entry names its field
    wind = world.setdefault("wind", {})
    plume = world.setdefault("plume", {})

    def given(name):
        return getattr(args, name, None) is not None

    if given("wind") or "speed_mps" not in wind:
        wind["speed_mps"] = args.wind if given("wind") else WORLD_FLAG_DEFAULTS["wind"]
    if given("wind_dir") or "direction_rad" not in wind:
        wind["direction_rad"] = args.wind_dir if given("wind_dir") else WORLD_FLAG_DEFAULTS["wind_dir"]
    if given("meander"):
        if args.meander < 0:
            raise ConfigError("--meander", args.meander, "must be >= 0")
        wind["meander_amplitude_rad"] = args.meander
    if given("plume") or "model" not in plume:
        spec = args.plume if given("plume") else WORLD_FLAG_DEFAULTS["plume"]
        if spec in ("gaussian", "filament"):
            plume["model"] = spec
        elif spec.startswith("file:") and len(spec) > 5:
            plume["model"] = "file"
            plume["path"] = spec[5:]
        else:
            raise ConfigError("--plume", spec, "must be gaussian, filament or file:PATH")
    if given("stability"):
        plume["stability"] = args.stability
    if given("laser_beams"):
        world.setdefault("laser", {})["beams"] = args.laser_beams
    if args.map:
        _fit_arena_to_map(world, args.map)
    return world


def _raw_world_file(path: str) -> dict:
    """The file's own entries (not the defaults filled in), so that only what it sets counts as set."""
    from sim.config import WorldConfig

    return WorldConfig.from_file(path).model_dump(exclude_unset=True)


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


def _check_engine_options(args) -> None:
    if args.engine == "batch":
        if args.devices != "sim":
            raise ConfigError("--devices", args.devices, "the batch engine simulates the robots' bodies itself; "
                              "emulated devices need --engine processes")
        if getattr(args, "agents_per_process", "auto") not in (None, "auto"):
            raise ConfigError("--agents-per-process", args.agents_per_process, "only the processes engine runs agents")
        for flag, value in (("--endpoint", args.endpoint), ("--swarm", args.swarm)):
            if value is not None:
                raise ConfigError(flag, value, "the batch engine uses no Zenoh; it needs --engine processes")
        if args.realtime:
            raise ConfigError("--realtime", True, "pacing to the wall clock needs --engine processes")


def agents_per_process_arg(text) -> int | str:
    if text in (None, "auto"):
        return "auto"
    try:
        n = int(text)
    except (TypeError, ValueError):
        n = 0
    if n < 1:
        raise ConfigError("--agents-per-process", text, "must be an integer >= 1 or auto")
    return n


def make_engine(args, world: dict, workdir: Path):
    """The engine a `swarm sim` run asked for (not started)."""
    if args.engine == "batch":
        from sim.batch import BatchEngine

        # a recording keeps the laser's full range (the batch engine's ray cut is for the brain only)
        return BatchEngine(args.robots, world, law=args.law, laser_reach=not getattr(args, "mcap", None))
    kw = dict(law=args.law, seed=args.seed, endpoint=args.endpoint, swarm_id=args.swarm, workdir=workdir,
              quiet=args.quiet, agents_per_process=agents_per_process_arg(getattr(args, "agents_per_process", "auto")))
    if args.devices == "emulated":
        from sim.emulated import EmulatedSwarm

        return EmulatedSwarm(args.robots, world, **kw)
    from sim.processes import SimSwarm

    return SimSwarm(args.robots, world, **kw)


def output_strides(n_robots: int, seconds: float, dt: float = 0.1) -> dict:
    """How much a run keeps, so that thousands of robots still give files and pictures of a
    sensible size: trajectory rows at most ~2 million, GIF frames at most ~150 with at most
    ~2000 robots drawn."""
    ticks = max(1, int(round(seconds / dt)))
    traj = max(1, math.ceil(n_robots * ticks / 2_000_000))
    frame = max(20, math.ceil(ticks / 150))
    record = max(1, math.ceil(n_robots / 100))  # MCAP: every tick up to 100 robots
    return {"trajectory": traj, "frame": frame, "gif": n_robots <= 2000, "record": record}


def run_sim(args) -> dict:
    """Run one `swarm sim` and write its outputs; returns summary.json's content."""
    from sim import output
    from sim.trial import TrialSetup
    from swarmd.control import ControlParams
    from swarmd.progress import progress_bar

    _check_engine_options(args)
    world = world_from_args(args)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("--out", args.out, f"cannot create ({exc.strerror})") from None
    for old in out.glob("snapshot_*.png"):
        old.unlink()

    t0 = time.monotonic()
    engine = make_engine(args, world, out)
    recording = None
    if getattr(args, "mcap", None):
        from swarmd.cli.mcap_log import SwarmRecording

        recording = SwarmRecording(args.mcap, epoch_s=time.time(), allow_overwrite=True, field="--mcap")
    wind = float(world["wind"]["speed_mps"])
    strides = output_strides(args.robots, args.seconds)
    if args.engine == "processes":
        print(f"swarm sim: serving Zenoh on {engine.endpoint} (swarm id '{engine.swarm_id}'); "
              f"starting {args.robots} swarmd agents...", flush=True)
    else:
        print(f"swarm sim: batch engine, {args.robots} robots in one process", flush=True)
    frames: list[dict] = []
    snap_every = max(1.0, args.seconds / 4)
    next_snap = [0.0]
    with engine:
        if args.engine == "processes":
            print(f"swarm sim: {args.robots} agents up in {time.monotonic() - t0:.1f} s", flush=True)
        params = ControlParams(formation=args.formation, d1_m=args.d1)
        delta_d = params.delta_d_m(wind, engine.law)
        bar = progress_bar(total=round(args.seconds, 1), unit="sim-s", disable=args.quiet,
                           bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} sim-s [{elapsed}<{remaining}]")
        wall0 = time.monotonic()

        def on_tick(w):
            if recording is not None and (w.tick % strides["record"] == 0 or w.tick == 1):
                server = getattr(engine, "server", None)
                recording.log_world(w, events=server.events if server is not None else None)
            bar.n = round(w.t, 1)
            if w.tick % 10 == 0:
                bar.refresh()
            if args.realtime:
                lag = wall0 + w.t - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
            if w.tick % strides["frame"] == 0 or w.tick == 1:
                poses = w.batch.pose[0] if hasattr(w, "batch") else np.array([w.poses()[r] for r in w.robot_ids])
                if strides["gif"]:
                    frames.append({"t": w.t, "poses": np.array(poses), "detecting": np.array(w.gas.detected, dtype=bool),
                                   "links": output.links_of(poses, delta_d)})
            if w.t + 1e-9 >= next_snap[0]:
                _snapshot(out / f"snapshot_{int(round(w.t)):04d}s.png", w, delta_d)
                next_snap[0] += snap_every

        setup = TrialSetup(seed=args.seed, formation=args.formation, d1_m=args.d1, upwind=args.upwind,
                           seconds=args.seconds, trajectory_stride=strides["trajectory"])
        try:
            outcome = engine.run_trial(setup, progress=on_tick)
        finally:
            if recording is not None:
                recording.close()
        bar.n = round(outcome["sim_seconds"], 1)
        bar.close()
    w = outcome["world"]
    _snapshot(out / f"snapshot_{int(round(w.t)):04d}s.png", w, delta_d)
    output.write_trajectory(out / "trajectory.csv", outcome["trajectory"])
    output.write_events(out / "events.jsonl", outcome["events"])
    summary = output.summary_of(outcome, args.seed)
    summary["delta_d_m"] = delta_d
    summary["endpoint"] = getattr(engine, "endpoint", None)
    summary["swarm_id"] = engine.swarm_id
    summary["plume"] = world["plume"].get("model")
    summary["trajectory_stride"] = strides["trajectory"]
    summary["mcap"] = str(args.mcap) if getattr(args, "mcap", None) else None
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    output.plot_formation_error(out / "formation_error.png", outcome["formation_error_series"],
                                outcome["time_to_formation_s"], outcome["formation_metric_label"])
    if not args.no_gif and frames:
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
    fm = s["line_metrics"] or {}
    print(f"swarm sim: {s['robots']} robots ({s['engine']} engine), wind {s['wind']['speed_mps']} m/s, "
          f"D1 = {s['d1_m']:.3f} m")
    name = "cross-wind line" if s["formation"] == "line" else s["formation"]
    if s["time_to_formation_s"] is not None:
        print(f"  {name} established at t = {s['time_to_formation_s']:.1f} s")
    else:
        print(f"  {name} not established")
    if s["formation"] == "line":
        print(f"  final: along-wind spread {fm.get('along_wind_spread_m', float('nan')):.3f} m, "
              f"mean gap {fm.get('gap_mean_m', float('nan')):.3f} m, gap error {100 * fm.get('gap_rel_error', float('nan')):.1f} %")
    else:
        m = s["formation_metrics"] or {}
        print(f"  final: mean nearest-neighbour distance {m.get('nn_mean_m', float('nan')):.3f} m "
              f"({m.get('nn_mean_m', float('nan')) / s['d1_m']:.2f} D1), error {100 * m.get('nn_rel_error', float('nan')):.1f} %")
    print("  first detection: " + (f"t = {fd['t_s']:.1f} s by {fd['robot']}" if fd else "none"))
    print(f"  collisions {s['collisions']}, dropped messages {s['dropped_messages']}, "
          f"{s['ticks']} ticks in {s['wall_seconds']:.1f} s wall")
    print(f"  outputs in {out}/: summary.json trajectory.csv events.jsonl snapshot_*.png formation_error.png run.gif")
    if s.get("mcap"):
        print(f"  recording: {s['mcap']} (MCAP, opens in Foxglove)")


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
    p = sub.add_parser("sim", help="run a simulated swarm (processes: real swarmd agents over Zenoh; batch: arrays)",
                       description="Run a simulated swarm. The processes engine starts the lockstep sim server and N "
                                   "swarmd agent processes on loopback; the batch engine steps every robot as arrays.")
    add_sim_arguments(p)
    p.set_defaults(func=cmd_sim)
    d = sub.add_parser("demo", help="the README's main job: 10 agents, 5 m/s, filament plume, 120 s")
    d.add_argument("--out", default="runs/demo")
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=cmd_demo)
