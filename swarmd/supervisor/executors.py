"""Where a campaign's configurations run: worker processes on this machine, or a Dask cluster.

    --executor local          worker processes here, one per core (the default; no cluster)
    --executor local:N        N worker processes here
    --executor dask:tcp://HOST:PORT   the workers of a running Dask scheduler (dask.distributed)

Both are a `concurrent.futures.Executor` (Dask's `Client.get_executor()`), so the campaign code
is the same for both: it submits plain-data work items (swarmd.supervisor.runner
`run_configuration`) and records what comes back; only the supervisor writes the database.
"""

from __future__ import annotations

import os
from concurrent.futures import Executor, ProcessPoolExecutor

from swarmd.errors import ConfigError

#: how long to wait for a Dask scheduler before giving up (s)
DASK_CONNECT_TIMEOUT_S = 10.0


class LocalExecutor:
    """Worker processes on this machine (spawned: a clean interpreter, no inherited threads)."""

    def __init__(self, workers: int):
        import multiprocessing

        self.workers = workers
        self.name = f"local:{workers}"
        self.pool: Executor = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))

    def submit(self, fn, *args):
        return self.pool.submit(fn, *args)

    def close(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)


class DaskExecutor:
    """The workers of a Dask scheduler; a worker that dies has its task rerun (by Dask, and by
    the campaign, which resubmits any configuration whose future failed)."""

    def __init__(self, address: str):
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - a dependency of the package
            raise ConfigError("--executor", f"dask:{address}", f"dask.distributed is not installed ({exc})") from None
        try:
            self.client = Client(address, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ConfigError("--executor", f"dask:{address}", f"cannot reach the Dask scheduler ({exc})") from None
        self.name = f"dask:{address}"
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))
        # pure=False: a resubmitted configuration runs again rather than reusing a lost result;
        # retries=1: Dask itself reruns a task whose worker died once before the campaign sees it
        self.pool = self.client.get_executor(pure=False, retries=1)

    def submit(self, fn, *args):
        return self.pool.submit(fn, *args)

    def close(self) -> None:
        self.client.close()


def parse_executor(text: str | None) -> tuple[str, str | int]:
    """'local' | 'local:N' | 'dask:tcp://HOST:PORT' -> (kind, argument); a ConfigError names it."""
    text = (text or "local").strip()
    if text == "local":
        return "local", max(1, os.cpu_count() or 1)
    if text.startswith("local:"):
        try:
            n = int(text[6:])
        except ValueError:
            n = 0
        if n < 1:
            raise ConfigError("--executor", text, "local:N needs a worker count N >= 1")
        return "local", n
    if text.startswith("dask:"):
        address = text[5:]
        if not address.startswith(("tcp://", "tls://", "inproc://")) or ":" not in address.split("://", 1)[1]:
            raise ConfigError("--executor", text, "dask:ADDRESS needs a scheduler address like tcp://10.0.0.5:8786")
        return "dask", address
    raise ConfigError("--executor", text, "must be local, local:N or dask:tcp://HOST:PORT")


def make_executor(text: str | None):
    kind, arg = parse_executor(text)
    if kind == "local":
        return LocalExecutor(int(arg))
    return DaskExecutor(str(arg))
