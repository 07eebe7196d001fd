"""The robot brain: the wind-biased potential-field formation control of paper section 3.

Pure numpy laws (one robot or a whole swarm), a validated parameter model and the stateful
per-robot `Controller` the agent calls each control period. See docs/control.md.
"""

from swarmd.control.controller import Controller
from swarmd.control.formation import formation_error, is_line
from swarmd.control.frames import cross_axis, from_wind_frame, pairwise_offsets, to_wind_frame, unit_wind
from swarmd.control.goal import upwind_force
from swarmd.control.hyperball import hyperball_force, hyperball_pair_forces
from swarmd.control.lineup import lineup_force, lineup_pair_forces, neighbour_mask
from swarmd.control.motion import desired_heading, heading_rate, motion_step, velocity_update, wrap_angle
from swarmd.control.obstacles import obstacle_force
from swarmd.control.params import ControlParams
from swarmd.control.swarm import swarm_formation_forces

__all__ = [
    "ControlParams",
    "Controller",
    "cross_axis",
    "desired_heading",
    "formation_error",
    "from_wind_frame",
    "heading_rate",
    "hyperball_force",
    "hyperball_pair_forces",
    "is_line",
    "lineup_force",
    "lineup_pair_forces",
    "motion_step",
    "neighbour_mask",
    "obstacle_force",
    "pairwise_offsets",
    "swarm_formation_forces",
    "to_wind_frame",
    "unit_wind",
    "upwind_force",
    "velocity_update",
    "wrap_angle",
]
