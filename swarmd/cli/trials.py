"""`swarm trials ...`: run, resume, show, export and report trial campaigns (docs/experiments.md)."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from swarmd.cli.args import int_at_least
from swarmd.errors import ConfigError
from swarmd.trajectory import TRAJECTORY_COLUMNS


def register(subparsers) -> None:
    p = subparsers.add_parser("trials", help="run trial campaigns and report their success rates")
    sub = p.add_subparsers(dest="trials_command", metavar="ACTION")
    sub.required = True

    run = sub.add_parser("run", help="plan a campaign from a TOML spec and run every trial")
    run.add_argument("spec", help="campaign spec (TOML), e.g. experiments/paper-4.1.4.toml")
    run.add_argument("--db", required=True, help="results SQLite file (created if missing)")
    run.add_argument("--repeats", type=int_at_least("--repeats", 1), help="override the spec's repetitions")
    run.add_argument("--limit", type=int_at_least("--limit", 1), help="run at most this many trials, then stop")
    _add_engine_arguments(run)
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument("--verbose", action="store_true", help="show the simulator's and agents' output")
    run.set_defaults(func=cmd_run)

    res = sub.add_parser("resume", help="finish an interrupted campaign (every trial not done, once)")
    res.add_argument("--db", required=True)
    res.add_argument("--campaign", type=int_at_least("--campaign", 1), help="campaign id (default: the unfinished one)")
    res.add_argument("--limit", type=int_at_least("--limit", 1))
    _add_engine_arguments(res)
    res.add_argument("--no-progress", action="store_true")
    res.add_argument("--verbose", action="store_true")
    res.set_defaults(func=cmd_resume)

    check = sub.add_parser("check", help="validate a spec and print its plan without running anything")
    check.add_argument("spec")
    check.add_argument("--repeats", type=int_at_least("--repeats", 1))
    check.add_argument("--json", action="store_true", help="print the plan as JSON")
    check.set_defaults(func=cmd_check)

    show = sub.add_parser("show", help="print the campaigns, or a campaign's success table or trials")
    show.add_argument("--db", required=True)
    show.add_argument("--campaign", type=int_at_least("--campaign", 1))
    show.add_argument("--trials", action="store_true", help="one line per trial instead of per configuration")
    show.add_argument("--list", action="store_true", help="list the campaigns in the database")
    show.add_argument("--json", action="store_true", help="print JSON instead of a table")
    show.set_defaults(func=cmd_show)

    exp = sub.add_parser("export", help="write a campaign's trials (or one trajectory) as CSV")
    exp.add_argument("--db", required=True)
    exp.add_argument("--campaign", type=int_at_least("--campaign", 1))
    exp.add_argument("--csv", nargs="?", const="-", default="-", metavar="FILE", help="output file (default stdout)")
    exp.add_argument("--trajectory", type=int_at_least("--trajectory", 1), metavar="TRIAL_ID",
                     help="export this trial's trajectory instead")
    exp.set_defaults(func=cmd_export)

    rep = sub.add_parser("report", help="success rates by rule with 95%% intervals and the model's prediction, "
                                         "pooled comparisons, tables and plots")
    rep.add_argument("--db", required=True)
    rep.add_argument("--campaign", type=int_at_least("--campaign", 1))
    rep.add_argument("--out", help="directory for table.{json,csv,md}, comparisons.{json,md} and the PNG plots")
    rep.add_argument("--json", action="store_true", help="print the table as JSON on stdout (one row per "
                                                         "configuration and rule)")
    rep.add_argument("--comparisons", action="store_true",
                     help="print the pooled comparisons (formation against formation, with tests) as JSON")
    rep.add_argument("--rule", help="only this rule (fused, per-robot, any-robot); default all")
    rep.set_defaults(func=cmd_report)


def _add_engine_arguments(p) -> None:
    from swarmd.supervisor.runner import ENGINES

    p.add_argument("--engine", choices=ENGINES, default="batch",
                   help="batch: each configuration's trials stepped together as arrays (default); "
                        "processes: every trial through real swarmd agent processes over Zenoh")
    p.add_argument("--executor", default="local",
                   help="where the batch engine runs configurations: local (worker processes here, the default), "
                        "local:N, or dask:tcp://HOST:PORT (a Dask scheduler; docs/experiments.md)")


# ---------------------------------------------------------------- helpers
def _store(path: str, must_exist: bool = True):
    from swarmd.supervisor.records import CampaignStore

    if must_exist and not Path(path).is_file():
        raise ConfigError("--db", path, "no such file")
    return CampaignStore(path)


def _open_executor(spec, args):
    """The executor a batch-engine campaign runs on, connected before anything is planned (an
    unreachable cluster fails with one line and leaves the database as it was); None for the
    processes engine and hardware."""
    from swarmd.supervisor.executors import make_executor, parse_executor

    if spec.mode == "sim" and args.engine == "batch":
        parse_executor(args.executor)
        return make_executor(args.executor)
    if args.executor != "local":
        raise ConfigError("--executor", args.executor, "only the batch engine runs on an executor")
    return None


def _execute(store, campaign_id: int, spec, args, executor) -> int:
    import signal

    from swarmd.supervisor.campaign import execute, execute_batches
    from swarmd.supervisor.runner import make_runner

    def _interrupt(signum, frame):
        raise KeyboardInterrupt

    # SIGTERM (and SIGINT even when started in the background, where it is ignored) stop the
    # campaign cleanly: the agents are shut down, the current trial stays pending for resume.
    signal.signal(signal.SIGTERM, _interrupt)
    signal.signal(signal.SIGINT, _interrupt)
    if executor is not None:
        counts = execute_batches(store, campaign_id, spec, executor, progress=not args.no_progress,
                                 limit=args.limit)
    else:
        runner = make_runner(spec, store, quiet=not args.verbose)
        try:
            counts = execute(store, campaign_id, runner, progress=not args.no_progress, limit=args.limit)
        finally:
            runner.close()
    print(f"campaign {campaign_id}: {counts['done']}/{counts['total']} trials done, "
          f"{counts['successes']} successes", file=sys.stderr)
    for tid, msg in counts["failed"].items():
        print(f"  trial {tid} not done: {msg}", file=sys.stderr)
    if counts["done"] < counts["total"]:
        print(f"  finish with: swarm trials resume --db {store.path}", file=sys.stderr)
        return 130 if counts["interrupted"] else (1 if counts["failed"] else 0)
    return 0


# ---------------------------------------------------------------- commands
def cmd_check(args) -> int:
    from swarmd.supervisor.plan import configurations
    from swarmd.supervisor.runner import check_worlds
    from swarmd.supervisor.spec import load_spec

    spec = load_spec(args.spec)
    if args.repeats:
        spec = spec.with_repetitions(args.repeats)
    if spec.mode == "sim":
        check_worlds(spec)
    configs = configurations(spec)
    if args.json:
        print(json.dumps({"name": spec.name, "mode": spec.mode, "repetitions": spec.repetitions,
                          "trials": len(configs) * spec.repetitions,
                          "configurations": [{"key": c.key, "d1_m": c.d1_m} for c in configs]}, indent=2))
        return 0
    print(f"{spec.name}: {len(configs)} configurations x {spec.repetitions} repetitions = "
          f"{len(configs) * spec.repetitions} trials ({spec.mode}); success by the {spec.trial.success} rule")
    sr = spec.swarm.source_region
    if sr is not None and spec.mode == "sim":
        from swarmd.supervisor.expect import campaign_footprint, expected

        fp = campaign_footprint(spec)
        print(f"  source region: upwind {sr.upwind_m[0]:g} to {sr.upwind_m[1]:g} m, across {sr.crosswind_m[0]:g} to "
              f"{sr.crosswind_m[1]:g} m of the release point; the formations' footprints by the model: upwind "
              f"{fp[0]:.2f} to {fp[1]:.2f} m, across {fp[2]:.2f} to {fp[3]:.2f} m")
    for c in configs:
        model = ""
        if sr is not None and spec.mode == "sim":
            m = expected(spec, c)
            model = "; model: " + ", ".join(f"{r} {v:.3f}" for r, v in m.items())
        print(f"  {c.key}  (D1 = {c.d1_m:.3f} m{model})")
    return 0


def cmd_run(args) -> int:
    from swarmd.supervisor.records import StoreLock
    from swarmd.supervisor.runner import check_worlds
    from swarmd.supervisor.spec import load_spec

    spec = load_spec(args.spec)
    if args.repeats:
        spec = spec.with_repetitions(args.repeats)
    if spec.mode == "sim":
        check_worlds(spec)
    executor = _open_executor(spec, args)
    try:
        with StoreLock(args.db), _store(args.db, must_exist=False) as store:
            for camp in store.unfinished():
                if camp["spec_sha256"] == spec.sha256():
                    raise ConfigError("--db", args.db, f"campaign {camp['id']} ({camp['name']}) with this spec is "
                                      f"unfinished: continue it with `swarm trials resume --db {args.db}`")
            cid = store.create_campaign(spec, Path(args.spec).read_text())
            print(f"campaign {cid}: {spec.name}, {store.counts(cid)['total']} trials planned in {args.db}",
                  file=sys.stderr)
            return _execute(store, cid, spec, args, executor)
    finally:
        if executor is not None:
            executor.close()


def cmd_resume(args) -> int:
    from swarmd.supervisor.records import StoreLock

    with StoreLock(args.db), _store(args.db) as store:
        if args.campaign is not None:
            camp = store.campaign(args.campaign)
        else:
            unfinished = store.unfinished()
            if not unfinished:
                print(f"every campaign in {args.db} is finished", file=sys.stderr)
                return 0
            if len(unfinished) > 1:
                ids = ", ".join(str(c["id"]) for c in unfinished)
                raise ConfigError("--campaign", None, f"several unfinished campaigns ({ids}): name one")
            camp = unfinished[0]
        spec = store.spec_of(camp["id"])
        counts = store.counts(camp["id"])
        executor = _open_executor(spec, args)
        try:
            print(f"campaign {camp['id']}: {camp['name']}, resuming with {counts['total'] - counts['done']} of "
                  f"{counts['total']} trials to run", file=sys.stderr)
            return _execute(store, camp["id"], spec, args, executor)
        finally:
            if executor is not None:
                executor.close()


def _print_rows(header: list[str], rows: list[list], as_json: bool = False, extra: dict | None = None) -> None:
    """A table, or with `as_json` one JSON document: {**extra, "rows": [{column: value}, ...]}."""
    if as_json:
        print(json.dumps({**(extra or {}), "rows": [dict(zip(header, r)) for r in rows]}, indent=2, default=str))
        return
    text = [[("" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))) for v in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in text)) if text else len(h) for i, h in enumerate(header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths)))
    for r in text:
        print("  ".join(v.ljust(w) for v, w in zip(r, widths)))


def cmd_show(args) -> int:
    from swarmd.supervisor.report import success_table

    with _store(args.db) as store:
        if args.list:
            rows = [[c["id"], c["name"], c["mode"], c["status"], f"{c['n_done']}/{c['n_trials']}", c["n_success"]]
                    for c in store.campaigns()]
            _print_rows(["id", "name", "mode", "status", "done", "successes"], rows, args.json)
            return 0
        camp = store.campaign(args.campaign)
        counts = store.counts(camp["id"])
        head = {"campaign": camp["id"], "name": camp["name"], "status": camp["status"], "done": counts["done"],
                "total": counts["total"], "successes": counts["successes"]}
        if not args.json:
            print(f"campaign {camp['id']}: {camp['name']} [{camp['status']}] {counts['done']}/{counts['total']} done, "
                  f"{counts['successes']} successes")
        if args.trials:
            cols = ["id", "config_key", "repetition", "status", "success", "established", "time_to_formation_s",
                    "first_detection_s", "detecting_robot", "formation_error", "collisions", "dropped_messages"]
            _print_rows(cols, [[r[c] for c in cols] for r in store.trials(camp["id"])], args.json, head)
            return 0
        table = success_table(store.iter_trials_for_stats(camp["id"]))
        _print_rows(
            ["plume", "wind", "robots", "formation", "D1_m", "law", "rule", "trials", "successes", "rate", "ci_low",
             "ci_high", "virtual"],
            [[r["plume"], r["wind_mps"], r["robots"], r["formation"], r["d1_m"], "yes" if r["d1_is_law"] else "",
              r["rule"], r["trials"], r["successes"], r["rate"], r["ci_low"], r["ci_high"], r["virtual_rate"]]
             for r in table],
            args.json, head,
        )
    return 0


def cmd_export(args) -> int:
    from swarmd.supervisor.records import export_rows

    with _store(args.db) as store:
        if args.trajectory is not None:
            rows = store.trajectory(args.trajectory)
            header = list(TRAJECTORY_COLUMNS)
            data = [list(r) for r in rows]
        else:
            camp = store.campaign(args.campaign)
            header, data = export_rows(store.trials(camp["id"]))
        out = sys.stdout if args.csv == "-" else open(args.csv, "w", newline="")
        try:
            w = csv.writer(out)
            w.writerow(header)
            w.writerows(data)
        finally:
            if out is not sys.stdout:
                out.close()
    return 0


def cmd_report(args) -> int:
    from swarmd.rules import check_rule
    from swarmd.supervisor.report import campaign_table, comparisons, comparisons_json, table_json, write_report

    if not args.out and not args.json and not args.comparisons:
        raise ConfigError("--out", None, "give --out DIR, --json, --comparisons, or several")
    rule = None if args.rule is None else check_rule(args.rule, "--rule")
    with _store(args.db) as store:
        camp = store.campaign(args.campaign)
        table = None
        if args.out:
            written = write_report(store, camp["id"], args.out, rule)
            table = written["table"]
            print(f"wrote {args.out}/table.{{json,csv,md}}, comparisons.{{json,md}} and {len(written['plots'])} plots",
                  file=sys.stderr)
        if table is None:
            table = campaign_table(store, camp["id"], rule)
        if args.json:
            print(table_json(table))
        if args.comparisons:
            print(comparisons_json(comparisons(table)))
    return 0
