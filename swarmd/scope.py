"""Where a robot's state goes and which states it hears: a world-fixed grid of cells.

A robot publishes its state under the cell it stands in (`swarm/<s>/robots/<r>/state/<cx>/<cy>`,
swarmd/keys.py) and subscribes to the 3 x 3 block of cells around its own. With a cell side
L >= Delta_d, every peer within Delta_d of a robot stands in that block, wherever in its cell
the robot is: Zenoh (the router, or the publishing peer) then delivers a robot only its
neighbourhood's states, while an observer's one wildcard (`swarm/<s>/robots/*/state/**`) still
sees everyone.

Hysteresis: when a robot crosses into a new cell it subscribes to the new block at once (never
missing a neighbour) but keeps the cells it is leaving until it is `hysteresis` x L inside the new
cell, so a robot wandering along a border does not re-declare its subscriptions every tick.

Pure functions and one small class: the agent (hardware and lockstep alike) and the batch
engine's delivery accounting use the same rules.
"""

from __future__ import annotations

import math

from swarmd.errors import ConfigError

Cell = tuple[int, int]

#: how deep into a new cell (fraction of L) a robot goes before it forgets the cells it left
HYSTERESIS = 0.2


def check_cell_size(cell_m: float, max_delta_d_m: float, field: str = "agent.cell_m") -> float:
    """A cell side no smaller than the largest Delta_d a robot can have (or a ConfigError)."""
    if isinstance(cell_m, bool) or not isinstance(cell_m, (int, float)) or not math.isfinite(cell_m):
        raise ConfigError(field, cell_m, "must be a finite number of metres")
    if cell_m < max_delta_d_m:
        raise ConfigError(field, cell_m, f"must be at least Delta_d ({max_delta_d_m:.3f} m at the law's lowest "
                                         "wind): a smaller cell would hide neighbours within Delta_d")
    return float(cell_m)


def cell_of(x: float, y: float, cell_m: float) -> Cell:
    """The cell a world position lies in."""
    return (math.floor(x / cell_m), math.floor(y / cell_m))


def block(cell: Cell) -> frozenset[Cell]:
    """The 3 x 3 cells around (and including) `cell`."""
    cx, cy = cell
    return frozenset((cx + dx, cy + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1))


def depth_inside(x: float, y: float, cell: Cell, cell_m: float) -> float:
    """How far (m) a position is inside a cell, from its nearest border (negative outside)."""
    cx, cy = cell
    return min(x - cx * cell_m, (cx + 1) * cell_m - x, y - cy * cell_m, (cy + 1) * cell_m - y)


class Scope:
    """The cells one robot subscribes to, with hysteresis. `update(x, y)` returns the cells to
    add and to drop (both empty when nothing changes)."""

    def __init__(self, cell_m: float, hysteresis: float = HYSTERESIS):
        self.cell_m = float(cell_m)
        self.hysteresis = float(hysteresis)
        self.cells: frozenset[Cell] = frozenset()
        self.home: Cell | None = None
        self.changes = 0  # how many times the subscription set changed

    def update(self, x: float, y: float) -> tuple[frozenset[Cell], frozenset[Cell]]:
        if not (math.isfinite(x) and math.isfinite(y)):
            return frozenset(), frozenset()
        here = cell_of(x, y, self.cell_m)
        need = block(here)
        add = need - self.cells
        drop: frozenset[Cell] = frozenset()
        if here != self.home and depth_inside(x, y, here, self.cell_m) >= self.hysteresis * self.cell_m:
            drop = self.cells - need  # settled in the new cell: forget the old block
            self.home = here
        elif self.home is None:
            self.home = here
        if add or drop:
            self.cells = (self.cells | add) - drop
            self.changes += 1
        return frozenset(add), drop
