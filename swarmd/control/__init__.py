"""The robot brain: the wind-biased potential-field formation control of paper section 3.

`brain_step` (brain.py) is the one implementation: pure numpy over arrays of robots, for one
robot or thousands and several independent trials at once. `Controller` is the per-robot wrapper
the swarmd agent calls; the batch engine (sim/batch.py) calls the brain directly. The laws it is
built of (lineup, hyperball, obstacles, goal, motion), the formations table, the formation
metrics and the "established" rule live in their own modules. See docs/control.md.
"""

from swarmd.control.brain import (
    BrainState,
    Neighbours,
    brain_step,
    complete_graph,
    control_dt,
    swarm_formation_forces,
    within_range,
)
from swarmd.control.controller import Controller
from swarmd.control.formations import (
    FORMATIONS,
    EstablishLimits,
    EstablishmentDetector,
    formation_holds,
)
from swarmd.control.frames import cross_axis, from_wind_frame, pairwise_offsets, to_wind_frame, unit_wind
from swarmd.control.goal import upwind_force
from swarmd.control.hyperball import hyperball_force, hyperball_pair_forces
from swarmd.control.lineup import lineup_force, lineup_pair_forces, neighbour_mask
from swarmd.control.metrics import formation_error, is_line, nearest_neighbour_metrics
from swarmd.control.motion import desired_heading, heading_rate, motion_step, velocity_update, wrap_angle
from swarmd.control.obstacles import obstacle_force
from swarmd.control.params import ControlParams

__all__ = [
    "FORMATIONS",
    "BrainState",
    "ControlParams",
    "Controller",
    "EstablishLimits",
    "EstablishmentDetector",
    "Neighbours",
    "brain_step",
    "complete_graph",
    "control_dt",
    "cross_axis",
    "desired_heading",
    "formation_error",
    "formation_holds",
    "from_wind_frame",
    "heading_rate",
    "hyperball_force",
    "hyperball_pair_forces",
    "is_line",
    "lineup_force",
    "lineup_pair_forces",
    "motion_step",
    "nearest_neighbour_metrics",
    "neighbour_mask",
    "obstacle_force",
    "pairwise_offsets",
    "swarm_formation_forces",
    "to_wind_frame",
    "unit_wind",
    "upwind_force",
    "velocity_update",
    "within_range",
    "wrap_angle",
]
