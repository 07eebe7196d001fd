"""Running a campaign's pending trials, recording each result as it comes: one trial at a time
through a runner (`execute`: the processes engine, hardware), or configurations as batches on an
executor (`execute_batches`: the batch engine)."""

from __future__ import annotations

import logging
import traceback
from typing import Protocol

from swarmd.errors import ConfigError, StopCampaign
from swarmd.supervisor.records import CampaignStore, TrialResult, TrialRow

log = logging.getLogger("swarmd.supervisor")


class TrialRunner(Protocol):
    """Runs one planned trial and reports its result (sim: SimRunner, robots: HardwareRunner)."""

    def run(self, trial: TrialRow, attempt: int) -> TrialResult: ...

    def recover(self) -> None:
        """Called after a trial raised: drop whatever state might be broken (e.g. relaunch)."""

    def close(self) -> None: ...


def execute(store: CampaignStore, campaign_id: int, runner: TrialRunner, *, progress: bool = True,
            max_attempts: int = 2, limit: int | None = None) -> dict:
    """Run every trial of the campaign that is not done. Returns the final counts.

    A trial whose runner raises is retried (after runner.recover()) up to max_attempts times in
    this run, then left pending with its error stored; the campaign stays unfinished. A
    KeyboardInterrupt or StopCampaign leaves the current trial pending and returns.
    `limit` stops after that many trials (for quick looks)."""
    from swarmd.progress import progress_bar

    counts = store.counts(campaign_id)
    pending = store.pending(campaign_id)
    if limit is not None:
        pending = spread_limit(pending, limit)
    bar = progress_bar(total=counts["total"], initial=counts["done"], unit="trial", disable=not progress,
                       dynamic_ncols=True, desc=f"campaign {campaign_id}")
    successes, done = counts["successes"], counts["done"]
    bar.set_postfix_str(f"successes {successes}/{done}")
    failed: dict[int, str] = {}
    try:
        for trial in pending:
            for _ in range(max_attempts):
                attempt = store.mark_running(trial.id)
                try:
                    result = runner.run(trial, attempt)
                except (KeyboardInterrupt, StopCampaign, ConfigError):
                    store.mark_failed_attempt(trial.id, "interrupted")
                    raise
                except Exception as exc:  # the world or an agent broke: record why, relaunch, retry
                    msg = f"{type(exc).__name__}: {exc}"
                    log.warning("trial %d attempt %d failed: %s", trial.id, attempt, msg)
                    log.debug("%s", traceback.format_exc())
                    store.mark_failed_attempt(trial.id, msg)
                    failed[trial.id] = msg
                    runner.recover()
                    continue
                store.record_result(trial.id, result, attempt)
                failed.pop(trial.id, None)
                done += 1
                successes += int(bool(result.success))
                bar.update(1)
                bar.set_postfix_str(f"successes {successes}/{done}")
                break
    except (KeyboardInterrupt, StopCampaign):
        bar.close()
        return _final_counts(store, campaign_id, True, failed)
    bar.close()
    return _final_counts(store, campaign_id, False, failed)


def _final_counts(store: CampaignStore, campaign_id: int, interrupted: bool, failed) -> dict:
    """The campaign's counts when a run ends (a campaign with every trial done is marked done;
    an interrupted run never marks it)."""
    counts = store.counts(campaign_id)
    if not interrupted and counts["done"] == counts["total"]:
        store.set_campaign_status(campaign_id, "done")
    counts["interrupted"] = interrupted
    counts["failed"] = failed
    return counts


def execute_batches(store: CampaignStore, campaign_id: int, spec, executor, *, progress: bool = True,
                    max_attempts: int = 2, limit: int | None = None) -> dict:
    """Run every trial of the campaign that is not done on the batch engine: the pending trials
    of each configuration are one work item, submitted to `executor` (swarmd.supervisor.executors);
    each result is recorded as it comes back, by this process alone, one trial per transaction.

    A work item whose future fails (a worker died, a trial raised) is resubmitted, up to
    max_attempts times; its trials stay pending otherwise. Interrupted (Ctrl-C, SIGTERM, or
    killed), the trials not recorded stay pending and `swarm trials resume` runs exactly those.
    `limit` runs at most that many trials (whole configurations first, then part of one)."""
    from concurrent.futures import FIRST_COMPLETED, wait

    from swarmd.progress import progress_bar
    from swarmd.supervisor.runner import configuration_work, run_configuration

    counts = store.counts(campaign_id)
    pending = store.pending(campaign_id)
    if limit is not None:
        pending = spread_limit(pending, limit)
    groups: dict[str, list[TrialRow]] = {}
    for t in pending:
        groups.setdefault(t.config_key, []).append(t)
    bar = progress_bar(total=counts["total"], initial=counts["done"], unit="trial", disable=not progress,
                       dynamic_ncols=True, desc=f"campaign {campaign_id}")
    successes, done = counts["successes"], counts["done"]
    bar.set_postfix_str(f"successes {successes}/{done}")
    failed: dict[int, str] = {}
    attempts: dict[str, int] = {}
    futures: dict = {}

    def submit(key: str) -> None:
        trials = groups[key]
        for t in trials:
            store.mark_running(t.id)
        attempts[key] = attempts.get(key, 0) + 1
        futures[executor.submit(run_configuration, configuration_work(trials, spec.swarm.control))] = key

    interrupted = False
    try:
        for key in groups:
            submit(key)
        while futures:
            finished, _ = wait(list(futures), return_when=FIRST_COMPLETED)
            for fut in finished:
                key = futures.pop(fut)
                try:
                    results = fut.result()
                except Exception as exc:  # a worker died or a trial raised: rerun the configuration
                    msg = f"{type(exc).__name__}: {exc}"
                    log.warning("configuration %s attempt %d failed: %s", key, attempts[key], msg)
                    for t in groups[key]:
                        store.mark_failed_attempt(t.id, msg)
                        failed[t.id] = msg
                    if attempts[key] < max_attempts:
                        submit(key)
                    continue
                for tid, result in results:
                    store.record_result(tid, result)
                    failed.pop(tid, None)
                    done += 1
                    successes += int(bool(result.success))
                    bar.update(1)
                bar.set_postfix_str(f"successes {successes}/{done}")
    except (KeyboardInterrupt, StopCampaign):
        interrupted = True
        for key in futures.values():
            for t in groups[key]:
                store.mark_failed_attempt(t.id, "interrupted")
    finally:
        bar.close()
    return _final_counts(store, campaign_id, interrupted, failed)


def spread_limit(pending: list[TrialRow], limit: int) -> list[TrialRow]:
    """At most `limit` trials sampled across configurations (round robin over them, each in its
    planned order), so a quick look sees every configuration rather than the first few."""
    by_key: dict[str, list[TrialRow]] = {}
    for t in pending:
        by_key.setdefault(t.config_key, []).append(t)
    queues = list(by_key.values())
    out: list[TrialRow] = []
    k = 0
    while len(out) < limit and any(queues):
        q = queues[k % len(queues)]
        if q:
            out.append(q.pop(0))
        k += 1
    return sorted(out, key=lambda t: (t.robots, t.id))
