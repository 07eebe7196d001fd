"""Polling helper for the driver tests: devices answer on their own threads."""

import time


def wait_for(pred, timeout=3.0, step=0.01):
    """Return pred()'s first truthy value, or fail the test after `timeout` seconds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(step)
    raise AssertionError("condition not met in time")
