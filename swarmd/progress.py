"""Progress bars for long jobs, shown only on a terminal.

Every bar in the project comes from `progress_bar`: on a terminal it is a tqdm bar on stderr; in a
log, a pipe or CI it is silent (tqdm's carriage-return redraws would flood the output). The
environment variable ``SWARM_PROGRESS`` overrides the terminal test: ``1`` draws bars everywhere,
``0`` never.

    from swarmd.progress import progress_bar
    for case in progress_bar(cases, desc="line vs free", unit="case"):
        ...
    with progress_bar(total=100, unit="trial", disable=args.quiet) as bar:
        bar.update()

A disabled bar still iterates and accepts every call (update, refresh, set_postfix_str, close),
so call sites need no second code path; it does not count, so never read ``bar.n`` for anything
but the bar itself.
"""

from __future__ import annotations

import os
import sys


def on_terminal(stream=None) -> bool:
    """Whether `stream` (default stderr) is a terminal."""
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def bars_wanted(stream=None) -> bool:
    """Whether a bar should be drawn on `stream`: SWARM_PROGRESS=1/0 if set, else on_terminal(stream)."""
    forced = os.environ.get("SWARM_PROGRESS", "").strip().lower()
    if forced in ("1", "yes", "true", "on", "always"):
        return True
    if forced in ("0", "no", "false", "off", "never"):
        return False
    return on_terminal(stream)


def progress_bar(iterable=None, *, disable: bool = False, file=None, **kwargs):
    """A tqdm bar (same arguments) on stderr (or `file`), disabled when `disable` is set or
    bars_wanted() says no."""
    from tqdm import tqdm

    stream = sys.stderr if file is None else file
    return tqdm(iterable, file=stream, disable=disable or not bars_wanted(stream), **kwargs)
