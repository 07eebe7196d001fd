"""Simulated campaigns on either engine: planned trials in, TrialResults out.

* batch (the default for campaigns): the pending trials of one configuration step together as
  one batch (sim/batch.py); configurations go to an executor (sim processes on this machine, or a
  Dask cluster) as plain data, and come back as results the supervisor alone writes to SQLite
  (swarmd/supervisor/campaign.py `execute_batches`).
* processes: every trial through the real system, one trial at a time (`SimRunner`): the sim
  server and N swarmd agent processes over Zenoh, kept open across trials with the same robot
  count (a reset is far cheaper than relaunching N processes). A trial runs with exactly the
  robots its configuration names: a swarm with a lost agent is relaunched before the next
  trial, and a trial that lost a robot on the way is not done (it is rerun).

A trial means the same on both: one TrialSetup (`setup_of`), one recorder, one outcome
(sim/trial.py), one "established" rule (swarmd.control.formations).

The supervisor is an application (ARCHITECTURE.md, layers): it imports the simulator directly.
"""

from __future__ import annotations

import time
from typing import Any

from swarmd.errors import ConfigError, SwarmdError
from swarmd.supervisor.records import TrialResult, TrialRow
from swarmd.supervisor.spec import CampaignSpec

ENGINES = ("batch", "processes")


def check_worlds(spec: CampaignSpec) -> None:
    """Validate the spec as deep as a run needs, before planning (`swarm trials check` and `run`):

    * every configuration's world against the simulator's WorldConfig (finite numbers, the
      wire's beam limit drivers.sim_protocol.MAX_BEAMS, ...);
    * every map the worlds name loads (sim.mapfile: fields, image, size limits), and every plume
      frames file loads (sim.plumes.frames);
    * every configuration's control parameters as the robots get them at the trial's reset
      (sim.trial.control_params: formation, D1, the world's robot limits and [swarm.control],
      checked against the law);
    * swarm.source_region holds every configuration's footprint by the coverage model
      (swarmd.supervisor.expect), so that no rate is that of a clipped footprint.
    """
    from sim.config import WorldConfig
    from sim.mapfile import load_map
    from sim.plumes.frames import load_frames
    from sim.trial import TrialSetup, control_params
    from swarmd.law import resolve_law
    from swarmd.supervisor.plan import configurations, world_overrides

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
        # what the robots run the trial with (the agents' reset, the batch engine's brain)
        try:
            control_params(spec.swarm.control, TrialSetup(formation=config.formation, d1_m=config.controller_d1,
                                                          control=spec.swarm.control_for(config.formation)),
                           world, law)
        except ConfigError as exc:
            field = exc.field.removeprefix("control.")
            field = field if field.startswith("swarm.") else f"swarm.control.{field}"
            raise ConfigError(f"{field} ({config.key})", exc.value, exc.reason) from None
    from swarmd.supervisor.expect import check_source_region

    check_source_region(spec)


def _file_error(field: str, path: str, exc: ConfigError) -> ConfigError:
    """One line naming the spec entry and the file, with the file's own bad field and value."""
    if exc.field == field or exc.value == path:
        return ConfigError(field, path, exc.reason)
    return ConfigError(field, path, f"{exc.field}={exc.value!r}: {exc.reason}")


#: outcome entries not stored in outcome_json (stored elsewhere, or not data)
_NOT_STORED = ("trajectory", "world", "events")


def result_from_outcome(outcome: dict[str, Any]) -> TrialResult:
    """An engine's outcome dict (sim/trial.py) -> TrialResult. Success is the recorder's
    detected_within_limit: the verdict of the trial's rule (swarmd.rules) on the window after the
    formation was established (swarmd.control.formations); every rule's verdict stays in the
    outcome ("rules")."""
    established = bool(outcome.get("established"))
    t_form = outcome.get("time_to_formation_s")
    first = outcome.get("first_detection") or None
    first_s = None if first is None else float(first["t_s"])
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
        outcome=kept, trajectory=[tuple(r) for r in outcome.get("trajectory") or []], events=events,
    )


def setup_of(trial: TrialRow):
    """The TrialSetup of a planned trial (both engines)."""
    from sim.trial import TrialSetup

    from swarmd.science.coverage import DEFAULT_S_TH

    p = trial.params
    return TrialSetup(
        seed=int(trial.seed), formation=trial.formation, d1_m=p["d1_m"], world=p["world"],
        release_region=tuple(p["release_region"]), time_limit_s=float(p["time_limit_s"]),
        max_formation_s=float(p["max_formation_s"]), record_trajectory=bool(p["record_trajectory"]),
        trajectory_stride=int(p.get("trajectory_stride", 1)), established=dict(p["established"]),
        control=dict(p.get("formation_control") or {}), rule=p.get("rule", "any-robot"),
        s_th=float(p.get("s_th", DEFAULT_S_TH)), virtual_sources=p.get("virtual_sources"),
        # every rule judges the whole window, so a trial is not cut short by its first detection
        stop_on_success=False,
    )


# ---------------------------------------------------------------------------- batch engine


def configuration_work(trials: list[TrialRow], swarm_control: dict) -> dict:
    """One unit of work for an executor: the trials of one configuration, as plain data."""
    first = trials[0]
    return {"robots": first.robots, "world": first.params["world"], "law": first.params["law"],
            "control": dict(swarm_control), "trials": [(t.id, t) for t in trials]}


def run_configuration(work: dict) -> list[tuple[int, TrialResult]]:
    """Run one configuration's trials as one batch (in whatever process the executor picked).
    Returns (trial id, result) pairs. A pure function of `work`: rerunning it gives the same."""
    from sim.batch import BatchEngine

    engine = BatchEngine(work["robots"], work["world"], law=work["law"], control=work["control"])
    ids = [tid for tid, _t in work["trials"]]
    outcomes = engine.run_trials([setup_of(t) for _tid, t in work["trials"]])
    return [(tid, result_from_outcome(o)) for tid, o in zip(ids, outcomes)]


# ---------------------------------------------------------------------------- processes engine


class SimRunner:
    """Trials through the real system, one at a time (the processes engine)."""

    def __init__(self, spec: CampaignSpec, quiet: bool = True):
        self.spec = spec
        self.quiet = quiet
        self._swarm = None
        self._robots: int | None = None
        self.launches = 0

    def _ensure(self, trial: TrialRow):
        """A swarm with exactly the trial's robots alive; a swarm that lost an agent is relaunched."""
        swarm = self._swarm
        if swarm is not None and self._robots == trial.robots:
            if swarm.server.alive() >= set(swarm.robot_ids) and all(swarm.agents.alive(r) for r in swarm.robot_ids):
                return swarm
        self.close()
        from sim.processes import SimSwarm

        swarm = SimSwarm(n_robots=trial.robots, world=trial.params["world"], law=trial.params["law"],
                         seed=self.spec.master_seed, quiet=self.quiet, control=dict(self.spec.swarm.control))
        self._swarm = swarm.__enter__()
        self._robots = trial.robots
        self.launches += 1
        return self._swarm

    def run(self, trial: TrialRow, attempt: int) -> TrialResult:
        swarm = self._ensure(trial)
        started = time.monotonic()
        outcome = swarm.run_trial(setup_of(trial))
        outcome.setdefault("wall_seconds", time.monotonic() - started)
        if outcome["robots"] != trial.robots or outcome.get("lost_robots"):
            lost = ", ".join(f"{x['robot']} at {x['t_s']:.1f} s" for x in outcome.get("lost_robots") or [])
            raise SwarmdError(f"trial ran with {outcome['robots'] - len(outcome.get('lost_robots') or [])} of "
                              f"{trial.robots} robots (lost {lost or 'before the start'}): not recorded, rerun")
        return result_from_outcome(outcome)

    def recover(self) -> None:
        self.close()

    def close(self) -> None:
        if self._swarm is not None:
            swarm, self._swarm, self._robots = self._swarm, None, None
            swarm.__exit__(None, None, None)


def make_runner(spec: CampaignSpec, store, quiet: bool = True, operator=None):
    """The one-trial-at-a-time runner of a spec: hardware, or the processes engine."""
    if spec.mode == "hardware":
        from swarmd.supervisor.hardware import HardwareRunner, console_operator

        return HardwareRunner(spec, store, operator=operator or console_operator)
    return SimRunner(spec, quiet=quiet)
