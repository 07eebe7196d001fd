"""Argument values shared by the `swarm` subcommands: a bad value names its flag.

Two forms of one set of rules: `parse_*` / `direction` take the raw text and raise ConfigError
(for values a command checks itself), and `positive_float`, `int_at_least`, `direction_arg`
wrap them as argparse types (argparse prints the same one line and exits 2).

Directions are radians everywhere (counter-clockwise from +x, where the air moves to); a value
may carry an explicit unit suffix: "1.57", "1.57rad", "90deg".
"""

from __future__ import annotations

import argparse
import math

from swarmd.errors import ConfigError
from swarmd.science.dispersion import STABILITY_CLASSES, parse_stability


# --- value parsers (ConfigError) ---------------------------------------------------------------
def parse_positive(name: str, raw) -> float:
    """A finite number > 0, or ConfigError naming the argument."""
    try:
        v = float(raw)
    except (TypeError, ValueError):
        raise ConfigError(name, raw, "must be a number") from None
    if not math.isfinite(v) or v <= 0:
        raise ConfigError(name, raw, "must be a finite number > 0")
    return v


def parse_count(name: str, raw, minimum: int = 1) -> int:
    try:
        v = int(str(raw).strip())
    except (TypeError, ValueError):
        raise ConfigError(name, raw, f"must be an integer >= {minimum}") from None
    if v < minimum:
        raise ConfigError(name, raw, f"must be an integer >= {minimum}")
    return v


def parse_pair(name: str, raw) -> tuple[float, float]:
    """'X,Y' -> (x, y), both finite."""
    parts = str(raw).split(",")
    if len(parts) != 2:
        raise ConfigError(name, raw, "must be two numbers separated by a comma, like 12.5,30")
    try:
        x, y = float(parts[0]), float(parts[1])
    except ValueError:
        raise ConfigError(name, raw, "must be two numbers separated by a comma, like 12.5,30") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ConfigError(name, raw, "must be finite")
    return x, y


def parse_region(raw) -> tuple[float, float]:
    w, h = parse_pair("--region", raw)
    if w <= 0 or h <= 0:
        raise ConfigError("--region", raw, "width and height must be > 0 m")
    return w, h


def parse_stability_arg(raw) -> str:
    try:
        return parse_stability(raw)
    except ConfigError:
        raise ConfigError("--stability", raw, f"unknown class, expected one of {', '.join(STABILITY_CLASSES)}") from None


def parse_list(name: str, raws, conv) -> list:
    """Values given as separate words and/or comma lists; for counts also ranges like 3-16."""
    out = []
    for raw in raws:
        for part in str(raw).split(","):
            part = part.strip()
            if not part:
                raise ConfigError(name, raw, "has an empty item")
            out.extend(conv(part))
    if not out:
        raise ConfigError(name, raws, "needs at least one value")
    return out


def direction(name: str, raw) -> float:
    """A direction in radians: a finite number, optionally suffixed 'rad' or 'deg'."""
    text = str(raw).strip().lower()
    scale = 1.0
    if text.endswith("deg"):
        text, scale = text[:-3], math.pi / 180.0
    elif text.endswith("rad"):
        text = text[:-3]
    try:
        v = float(text) * scale
    except ValueError:
        raise ConfigError(name, raw, "must be an angle in radians (or with a unit: 1.57rad, 90deg)") from None
    if not math.isfinite(v):
        raise ConfigError(name, raw, "must be finite")
    return v


# --- argparse types ----------------------------------------------------------------------------


def arg_type(parse):
    """An argparse type from a value parser that raises ConfigError."""

    def convert(text: str):
        try:
            return parse(text)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return convert


def direction_arg(name: str):
    return arg_type(lambda text: direction(name, text))


def finite_float(name: str):
    """Any finite number."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise ConfigError(name, text, "not a number") from None
        if not math.isfinite(v):
            raise ConfigError(name, text, "must be finite")
        return v

    return arg_type(parse)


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
