"""Where a robot's state goes and which states it hears: a world-fixed grid of cells.

A robot publishes its state under the cell it stands in (`swarm/<s>/robots/<r>/state/<cx>/<cy>`,
swarmd/keys.py) and subscribes to every cell that holds a point within its reach: Delta_d plus a
margin for how far it can move before its next update. With a cell side L >= Delta_d that is the
3 x 3 (at worst 4 x 4) block around it. Zenoh (the router, or the publishing peer) then delivers
a robot only its neighbourhood's states, while an observer's one wildcard
(`swarm/<s>/robots/*/state/**`) still sees everyone.

Hysteresis: a cell needed is subscribed at once (no neighbour is ever missed), a cell no longer
needed is kept until the robot is `hysteresis` x L beyond its reach from it, so a robot wandering
along a border does not re-declare its subscriptions every tick.

Pure functions and one small class: the agent (hardware and lockstep alike) and the batch
engine's delivery accounting use the same rules.
"""

from __future__ import annotations

import math

from swarmd.errors import ConfigError

Cell = tuple[int, int]

#: how deep into a new cell (fraction of L) a robot goes before it forgets the cells it left
HYSTERESIS = 0.2


#: how far (m) beyond Delta_d a robot subscribes: covers its motion until the next update
#: (0.1 m/s x 0.1 s = 1 cm at the defaults) and pose noise, with room to spare
MARGIN_M = 0.1


def check_cell_size(cell_m: float, delta_d_m: float, field: str = "agent.cell_m") -> float:
    """A cell side no smaller than Delta_d (its smallest value, control.delta_d_m), or a ConfigError."""
    if isinstance(cell_m, bool) or not isinstance(cell_m, (int, float)) or not math.isfinite(cell_m):
        raise ConfigError(field, cell_m, "must be a finite number of metres")
    if cell_m < delta_d_m:
        raise ConfigError(field, cell_m, f"must be at least Delta_d (control.delta_d_m = {delta_d_m:g} m): "
                                         "cells smaller than the neighbourhood multiply the subscriptions")
    return float(cell_m)


def cell_of(x: float, y: float, cell_m: float) -> Cell:
    """The cell a world position lies in."""
    return (math.floor(x / cell_m), math.floor(y / cell_m))


def cells_within(x: float, y: float, reach: float, cell_m: float) -> frozenset[Cell]:
    """Every cell that holds a point within `reach` of (x, y) (those the square of half-side
    `reach` touches: 3 x 3 when reach <= cell_m / 2 + the distance to the border, 4 x 4 at worst
    for reach <= cell_m, more for a larger reach)."""
    x0, x1 = math.floor((x - reach) / cell_m), math.floor((x + reach) / cell_m)
    y0, y1 = math.floor((y - reach) / cell_m), math.floor((y + reach) / cell_m)
    return frozenset((cx, cy) for cx in range(x0, x1 + 1) for cy in range(y0, y1 + 1))


def distance_to_cell(x: float, y: float, cell: Cell, cell_m: float) -> float:
    """Distance (m) from a point to the nearest point of a cell (0 inside it)."""
    cx, cy = cell
    dx = max(cx * cell_m - x, 0.0, x - (cx + 1) * cell_m)
    dy = max(cy * cell_m - y, 0.0, y - (cy + 1) * cell_m)
    return math.hypot(dx, dy)


class Scope:
    """The cells one robot subscribes to, with hysteresis.

    `update(x, y, reach)` makes sure every cell holding a point within `reach` of the robot is
    subscribed (added at once), and forgets a cell only once it is more than reach + hysteresis x L
    away: a robot wandering along a border keeps its subscriptions. Returns (added, dropped)."""

    def __init__(self, cell_m: float, hysteresis: float = HYSTERESIS):
        self.cell_m = float(cell_m)
        self.hysteresis = float(hysteresis)
        self.cells: frozenset[Cell] = frozenset()
        self.changes = 0  # how many times the subscription set changed

    def update(self, x: float, y: float, reach: float) -> tuple[frozenset[Cell], frozenset[Cell]]:
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(reach)):
            return frozenset(), frozenset()
        need = cells_within(x, y, reach, self.cell_m)
        add = need - self.cells
        keep_within = reach + self.hysteresis * self.cell_m
        drop = frozenset(c for c in self.cells - need if distance_to_cell(x, y, c, self.cell_m) > keep_within)
        if add or drop:
            self.cells = (self.cells | add) - drop
            self.changes += 1
        return frozenset(add), drop
