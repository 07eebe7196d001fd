"""Zenoh key expressions: the public, versioned contract documented in docs/protocol.md.

Every key is built here so that the agent, the sim, the supervisor and the tests agree.
"""

from __future__ import annotations

import re

#: 2: acknowledged control (`id`, robots/<r>/ack), the dead-man heartbeat, acknowledged pose fixes,
#: richer status (docs/protocol.md, "Changes"). 3: states published under the cell the robot
#: stands in (.../state/<cx>/<cy>), subscribed by cell; the lockstep census. Messages keep schema
#: version 1: every change is an added optional field, a new key or a new event kind.
PROTOCOL_VERSION = 3

#: robot and swarm ids: one key chunk
ID_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def check_id(kind: str, value: str) -> str:
    """Robot and swarm ids are one key chunk: letters, digits, '_' and '-' only."""
    if not isinstance(value, str) or not ID_PATTERN.match(value):
        from swarmd.errors import ConfigError

        raise ConfigError(kind, value, "must be 1-64 characters of [A-Za-z0-9_-]")
    return value


def robot_root(swarm: str, robot: str) -> str:
    return f"swarm/{swarm}/robots/{robot}"


def state(swarm: str, robot: str) -> str:
    """A robot's state without a cell (protocol 2 agents, and tools that do not know the cell)."""
    return f"{robot_root(swarm, robot)}/state"


def state_in_cell(swarm: str, robot: str, cell: tuple[int, int]) -> str:
    """A robot's state, published under the cell it stands in (swarmd/scope.py)."""
    return f"{robot_root(swarm, robot)}/state/{int(cell[0])}/{int(cell[1])}"


def state_cell(swarm: str, cell: tuple[int, int]) -> str:
    """Every robot's state published in one cell: what an agent subscribes to."""
    return f"swarm/{swarm}/robots/*/state/{int(cell[0])}/{int(cell[1])}"


def state_own(swarm: str, robot: str) -> str:
    """Every key a robot's state may take (with or without a cell): for access control."""
    return f"{robot_root(swarm, robot)}/state/**"


def state_all(swarm: str) -> str:
    """Every robot's state in every cell, and states without a cell: one wildcard for observers."""
    return f"swarm/{swarm}/robots/*/state/**"


def cell_of_key(key: str) -> tuple[int, int] | None:
    """The cell of a key 'swarm/<s>/robots/<r>/state/<cx>/<cy>', or None."""
    parts = str(key).split("/")
    if len(parts) == 7 and parts[4] == "state":
        try:
            return int(parts[5]), int(parts[6])
        except ValueError:
            return None
    return None


def liveliness(swarm: str, robot: str) -> str:
    return robot_root(swarm, robot)


def liveliness_all(swarm: str) -> str:
    return f"swarm/{swarm}/robots/*"


def event(swarm: str, robot: str) -> str:
    return f"{robot_root(swarm, robot)}/event"


def event_all(swarm: str) -> str:
    return f"swarm/{swarm}/robots/*/event"


def status(swarm: str, robot: str) -> str:
    """Once a second: the agent's counters (drops by cause, overruns, running/e-stop flags)."""
    return f"{robot_root(swarm, robot)}/status"


def status_all(swarm: str) -> str:
    return f"swarm/{swarm}/robots/*/status"


def control(swarm: str) -> str:
    return f"swarm/{swarm}/control"


def robot_control(swarm: str, robot: str) -> str:
    return f"{robot_root(swarm, robot)}/control"


def wind(swarm: str) -> str:
    return f"swarm/{swarm}/wind"


def heartbeat(swarm: str) -> str:
    """The dead-man heartbeat: robots with a heartbeat timeout move only while they hear it."""
    return f"swarm/{swarm}/heartbeat"


def ack(swarm: str, robot: str) -> str:
    """A robot's acknowledgements of control messages and pose fixes that carry an `id`."""
    return f"{robot_root(swarm, robot)}/ack"


def ack_all(swarm: str) -> str:
    return f"swarm/{swarm}/robots/*/ack"


def pose_fix(swarm: str, robot: str) -> str:
    """External pose corrections (e.g. a motion-capture or AMCL stream) for one robot."""
    return f"{robot_root(swarm, robot)}/pose_fix"


def ack(swarm: str, robot: str) -> str:
    """A robot's acknowledgements of control messages that carry an id (protocol draft v2)."""
    return f"{robot_root(swarm, robot)}/ack"


def heartbeat(swarm: str) -> str:
    """The supervisor's dead-man heartbeat (protocol draft v2)."""
    return f"swarm/{swarm}/heartbeat"


# Lockstep protocol between the sim server and the sim drivers.
def sim_obs(swarm: str, robot: str) -> str:
    return f"sim/{swarm}/robots/{robot}/obs"


def sim_cmd(swarm: str, robot: str) -> str:
    return f"sim/{swarm}/robots/{robot}/cmd"


def sim_cmd_all(swarm: str) -> str:
    return f"sim/{swarm}/robots/*/cmd"


def sim_census(swarm: str) -> str:
    """Lockstep: after every member's state of a tick, how many states each cell holds."""
    return f"sim/{swarm}/census"


def sim_control(swarm: str) -> str:
    return f"sim/{swarm}/control"


def sim_status(swarm: str) -> str:
    return f"sim/{swarm}/status"


def robot_of(key: str) -> str | None:
    """The robot id in a key 'swarm/<s>/robots/<r>/...' or 'sim/<s>/robots/<r>/...'."""
    parts = str(key).split("/")
    if len(parts) >= 4 and parts[2] == "robots":
        return parts[3]
    return None
