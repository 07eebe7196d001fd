"""The simulated-swarm runner: every trial through the real system (sim server + swarmd agents,
commanded over Zenoh), via the launcher of the `sim` package.

One SimSwarm (server and N agent processes) is kept open across trials with the same robot count:
a reset between trials costs far less than relaunching N Python processes and Zenoh sessions.
A trial that raises closes the swarm (`recover`) and the next trial relaunches it.

The supervisor is an application (ARCHITECTURE.md, layers): it imports the simulator directly.
"""

from __future__ import annotations

import time
from typing import Any

from swarmd.errors import ConfigError
from swarmd.supervisor.records import TrialResult, TrialRow
from swarmd.supervisor.spec import CampaignSpec


def _launcher():
    from sim import launcher

    return launcher


def check_worlds(spec: CampaignSpec) -> None:
    """Validate the spec as deep as a run needs, before planning (`swarm trials check` and `run`):

    * every configuration's world against the simulator's WorldConfig (finite numbers, the
      wire's beam limit drivers.sim_protocol.MAX_BEAMS, ...);
    * every map the worlds name loads (sim.mapfile: fields, image, size limits), and every plume
      frames file loads (sim.plumes.frames);
    * every configuration's control parameters as the agents get them at the trial's reset
      (formation, D1, the world's robot limits and [swarm.control], checked against the law);
    * the launcher can honour the spec's "established" thresholds.
    """
    from swarmd.control.params import ControlParams
    from swarmd.law import resolve_law
    from swarmd.supervisor.plan import configurations, world_overrides

    from sim import launcher
    from sim.config import WorldConfig
    from sim.mapfile import load_map
    from sim.plumes.frames import load_frames

    est = spec.trial.established.model_dump()
    fixed = {"gap_max_rel_error": launcher.LINE_GAP, "spread_max_d1": launcher.LINE_SPREAD,
             "nn_max_rel_error": launcher.HYPERBALL_NN, "hold_s": launcher.ESTABLISH_HOLD_S}
    if "established" not in _setup_fields():
        for name, value in est.items():
            if abs(value - fixed[name]) > 1e-12:
                raise ConfigError(f"trial.established.{name}", value,
                                  f"the simulator's launcher fixes this at {fixed[name]:g}")
    law = resolve_law(spec.swarm.law, field="swarm.law")
    maps_done: set = set()
    frames_done: set = set()
    for config in configurations(spec):
        where = f"world ({config.key})"
        try:
            world = WorldConfig.model_validate(world_overrides(spec, config))
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc.field}", exc.value, exc.reason) from None
        arena = world.arena
        if arena.map and (arena.map, arena.unknown_is_occupied) not in maps_done:
            try:
                load_map(arena.map, unknown_is_occupied=arena.unknown_is_occupied)
            except ConfigError as exc:
                raise _file_error("arena.map", arena.map, exc) from None
            maps_done.add((arena.map, arena.unknown_is_occupied))
        if world.plume.model == "file" and world.plume.path not in frames_done:
            try:
                load_frames(world.plume.path)
            except ConfigError as exc:
                raise _file_error("plume.path", world.plume.path, exc) from None
            frames_done.add(world.plume.path)
        # what the launcher sends the agents at the trial's reset (sim.launcher.SimSwarm.run_trial)
        rc = world.robot
        params = {"formation": config.formation, "d1_m": config.controller_d1, "robot_radius_m": rc.radius_m,
                  "v_max_mps": rc.v_max_mps, "omega_max_rps": rc.omega_max_rps, **spec.swarm.control}
        try:
            ControlParams.from_dict(params, origin="swarm.control").check_law(law)
        except ConfigError as exc:
            field = exc.field if exc.field.startswith("swarm.") else f"swarm.control.{exc.field}"
            raise ConfigError(f"{field} ({config.key})", exc.value, exc.reason) from None


def _file_error(field: str, path: str, exc: ConfigError) -> ConfigError:
    """One line naming the spec entry and the file, with the file's own bad field and value."""
    if exc.field == field or exc.value == path:
        return ConfigError(field, path, exc.reason)
    return ConfigError(field, path, f"{exc.field}={exc.value!r}: {exc.reason}")


def _setup_fields() -> set[str]:
    import dataclasses

    from sim.launcher import TrialSetup

    return {f.name for f in dataclasses.fields(TrialSetup)}


#: outcome entries not stored in outcome_json (stored elsewhere, or not data)
_NOT_STORED = ("trajectory", "world", "events")


def result_from_outcome(outcome: dict[str, Any], stride: int = 1) -> TrialResult:
    """A launcher outcome dict -> TrialResult. Success is the launcher's detected_within_limit:
    it watches every tick, and applies the rule of swarmd.supervisor.established."""
    established = bool(outcome.get("established"))
    t_form = outcome.get("time_to_formation_s")
    first = outcome.get("first_detection") or None
    first_s = None if first is None else float(first["t_s"])
    traj = outcome.get("trajectory") or []
    if stride > 1 and traj:
        traj = [r for r in traj if int(_traj_row(r)[0]) % stride == 0]
    kept = {k: v for k, v in outcome.items() if k not in _NOT_STORED}
    events = [{"robot": e.get("robot"), "t": e.get("t"), "kind": e.get("kind", "?"), "detail": e.get("detail")}
              for e in outcome.get("events") or [] if isinstance(e, dict)]
    return TrialResult(
        success=bool(outcome.get("detected_within_limit")) and established, established=established,
        time_to_formation_s=None if t_form is None else float(t_form),
        first_detection_s=first_s, detecting_robot=None if first is None else str(first.get("robot")),
        formation_error=outcome.get("formation_error"), collisions=int(outcome.get("collisions") or 0),
        dropped_messages=int(outcome.get("dropped_messages") or 0),
        faults=[str(f) for f in outcome.get("faults") or []],
        sim_seconds=outcome.get("sim_seconds"), wall_seconds=float(outcome.get("wall_seconds") or 0.0),
        outcome=kept, trajectory=[_traj_row(r) for r in traj], events=events,
    )


def _traj_row(r) -> tuple:
    """(tick, t, robot, x, y, theta, v, omega, gas, detection) from a launcher row (10 fields,
    or 8 without the command)."""
    if isinstance(r, dict):
        return (r["tick"], r["t"], r["robot"], r["x"], r["y"], r["theta"], r.get("v"), r.get("omega"),
                r.get("gas"), r.get("detection"))
    r = tuple(r)
    if len(r) == 8:
        return r[:6] + (None, None) + r[6:]
    return r


class SimRunner:
    def __init__(self, spec: CampaignSpec, quiet: bool = True):
        self.spec = spec
        self.quiet = quiet
        self._swarm = None
        self._robots: int | None = None
        self.launches = 0

    def _ensure(self, trial: TrialRow):
        if self._swarm is not None and self._robots == trial.robots:
            return self._swarm
        self.close()
        launcher = _launcher()
        swarm = launcher.SimSwarm(n_robots=trial.robots, world=trial.params["world"], law=trial.params["law"],
                                  seed=self.spec.master_seed, quiet=self.quiet,
                                  **self._extra_kwargs(launcher))
        self._swarm = swarm.__enter__()
        self._robots = trial.robots
        self.launches += 1
        return self._swarm

    def _extra_kwargs(self, launcher) -> dict:
        """Optional launcher arguments, passed only when the launcher takes them."""
        import inspect

        sig = inspect.signature(launcher.SimSwarm)
        extra: dict = {}
        if "control" in sig.parameters and self.spec.swarm.control:
            extra["control"] = dict(self.spec.swarm.control)
        return extra

    def run(self, trial: TrialRow, attempt: int) -> TrialResult:
        launcher = _launcher()
        swarm = self._ensure(trial)
        p = trial.params
        setup_kwargs = dict(
            seed=int(trial.seed), formation=trial.formation, d1_m=p["d1_m"], world=p["world"],
            release_region=tuple(p["release_region"]), time_limit_s=float(p["time_limit_s"]),
            max_formation_s=float(p["max_formation_s"]), record_trajectory=bool(p["record_trajectory"]),
        )
        if "established" in _setup_fields():
            setup_kwargs["established"] = dict(p["established"])
        started = time.monotonic()
        outcome = swarm.run_trial(launcher.TrialSetup(**setup_kwargs))
        outcome.setdefault("wall_seconds", time.monotonic() - started)
        return result_from_outcome(outcome, int(p.get("trajectory_stride", 1)))

    def recover(self) -> None:
        self.close()

    def close(self) -> None:
        if self._swarm is not None:
            swarm, self._swarm, self._robots = self._swarm, None, None
            swarm.__exit__(None, None, None)


def make_runner(spec: CampaignSpec, store, quiet: bool = True, operator=None):
    if spec.mode == "hardware":
        from swarmd.supervisor.hardware import HardwareRunner, console_operator

        return HardwareRunner(spec, store, operator=operator or console_operator)
    return SimRunner(spec, quiet=quiet)
