"""The one schema of a trajectory row: one robot at one tick, what it observed and was commanded.

Every trajectory the project writes uses it: `swarm sim`'s trajectory.csv, the SQLite trajectory
table of a campaign and `swarm trials export --trajectory`. Files carry the CSV header below and
are read back by column name (tests check every writer against it).
"""

from __future__ import annotations

#: (name, unit, meaning), in column order
TRAJECTORY_FIELDS = (
    ("tick", "", "lockstep tick of the observation"),
    ("t_s", "s", "sim time of the observation"),
    ("robot", "", "robot id"),
    ("x_m", "m", "observed x (world frame)"),
    ("y_m", "m", "observed y"),
    ("theta_rad", "rad", "observed heading"),
    ("v_cmd_mps", "m/s", "forward speed commanded at this tick"),
    ("omega_cmd_rps", "rad/s", "turn rate commanded at this tick"),
    ("gas", "g/m^3 (sim)", "gas reading"),
    ("detection", "0/1", "the gas sensor's detection flag"),
)

TRAJECTORY_COLUMNS = tuple(name for name, _unit, _meaning in TRAJECTORY_FIELDS)
TRAJECTORY_HEADER = ",".join(TRAJECTORY_COLUMNS)
