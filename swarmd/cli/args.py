"""argparse value types shared by the `swarm` subcommands: a bad value names its flag."""

from __future__ import annotations

import argparse
import math


def positive_float(name: str):
    """A finite number > 0."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}={text!r}: not a number") from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"{name}={text!r}: must be a number > 0")
        return v

    return parse


def int_at_least(name: str, lowest: int):
    """An integer >= lowest."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}={text!r}: must be an integer >= {lowest}") from None
        if v < lowest:
            raise argparse.ArgumentTypeError(f"{name}={text!r}: must be an integer >= {lowest}")
        return v

    return parse
