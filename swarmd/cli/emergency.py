"""The console's one way to e-stop robots: `send_estop(session, swarm, robot=None)`.

Every e-stop the console sends (the web view's button) goes through this function. It is the
acknowledged e-stop of protocol 2 (swarmd.station.Commander, the same code as `swarm estop`): a
control message `{"cmd": "estop", "id": ...}` on swarm/<s>/control (every robot) or
swarm/<s>/robots/<r>/control (one robot), sent at once, then re-sent to each robot that has not
acknowledged until all have or the timeout passes. Whether it reaches anyone is the router's
decision: under deploy/zenoh/router-secure.json5 only the supervisor identity may publish
control, so the session must be opened with the supervisor's credentials.
"""

from __future__ import annotations

import secrets
import time

from swarmd import keys

#: how long the e-stop is re-sent to robots that have not acknowledged it (s)
ACK_TIMEOUT_S = 3.0


def estop_id() -> str:
    """A control id (protocol v2: 1-64 chars of [A-Za-z0-9_.:-]) unique to this e-stop."""
    return f"estop-{int(time.time() * 1000)}-{secrets.token_hex(4)}"


def send_estop(session, swarm: str, robot: str | None = None, timeout_s: float = ACK_TIMEOUT_S):
    """E-stop every robot of `swarm` (or one `robot`), re-sent until acknowledged; returns the
    swarmd.station.Outcome (its `id` is the control id sent; `ok` when every robot acknowledged)."""
    from swarmd.station import Commander

    keys.check_id("swarm", swarm)
    if robot is not None:
        keys.check_id("robot", robot)
    commander = Commander(session, swarm, source="console")
    try:
        return commander.control("estop", robots=None if robot is None else [robot], timeout_s=timeout_s,
                                 cid=estop_id())
    finally:
        commander.close()
