"""Progress bars for long jobs, shown only on a terminal.

Every bar in the project comes from `progress_bar`: on a terminal it is a tqdm bar on stderr; in a
log, a pipe or CI it is silent (tqdm's redraws would flood the output), unless forced on.
"""

from __future__ import annotations

import sys


def on_terminal(stream=None) -> bool:
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def progress_bar(*, disable: bool = False, file=None, **kwargs):
    """A tqdm bar (same arguments), disabled when `disable` is set or stderr is not a terminal."""
    from tqdm import tqdm

    stream = sys.stderr if file is None else file
    return tqdm(file=stream, disable=disable or not on_terminal(stream), **kwargs)
