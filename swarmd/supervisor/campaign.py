"""Running a campaign's pending trials through a runner, recording each result as it comes."""

from __future__ import annotations

import logging
import traceback
from typing import Protocol

from swarmd.errors import ConfigError
from swarmd.supervisor.records import CampaignStore, TrialResult, TrialRow

log = logging.getLogger("swarmd.supervisor")


class TrialRunner(Protocol):
    """Runs one planned trial and reports its result (sim: SimRunner, robots: HardwareRunner)."""

    def run(self, trial: TrialRow, attempt: int) -> TrialResult: ...

    def recover(self) -> None:
        """Called after a trial raised: drop whatever state might be broken (e.g. relaunch)."""

    def close(self) -> None: ...


class StopCampaign(Exception):
    """The operator asked to stop; trials not done stay pending for `swarm trials resume`."""


def execute(store: CampaignStore, campaign_id: int, runner: TrialRunner, *, progress: bool = True,
            max_attempts: int = 2, limit: int | None = None) -> dict:
    """Run every trial of the campaign that is not done. Returns the final counts.

    A trial whose runner raises is retried (after runner.recover()) up to max_attempts times in
    this run, then left pending with its error stored; the campaign stays unfinished. A
    KeyboardInterrupt or StopCampaign leaves the current trial pending and returns.
    `limit` stops after that many trials (for quick looks)."""
    from tqdm import tqdm

    counts = store.counts(campaign_id)
    pending = store.pending(campaign_id)
    if limit is not None:
        pending = pending[:limit]
    bar = tqdm(total=counts["total"], initial=counts["done"], unit="trial", disable=not progress,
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
        counts = store.counts(campaign_id)
        counts["interrupted"] = True
        counts["failed"] = failed
        return counts
    bar.close()
    counts = store.counts(campaign_id)
    if counts["done"] == counts["total"]:
        store.set_campaign_status(campaign_id, "done")
    counts["interrupted"] = False
    counts["failed"] = failed
    return counts
