"""The console's one way to e-stop robots: `send_estop(session, swarm, robot=None)`.

Every e-stop the console sends (the web view's button today) goes through this function, so that
pointing it at the acknowledged e-stop of protocol v2 is a change in one place. The message is a
control message `{"cmd": "estop", "id": ...}` on swarm/<s>/control (every robot) or
swarm/<s>/robots/<r>/control (one robot), published with real-time priority. Whether it reaches
anyone is the router's decision: under deploy/zenoh/router-secure.json5 only the supervisor
identity may publish control, so the session must be opened with the supervisor's credentials.
"""

from __future__ import annotations

import secrets
import time

import zenoh

from swarmd import keys
from swarmd.bus import MSGPACK
from swarmd.messages import pack

#: How long to wait for the router to have told us about the robots' subscriptions (a session
#: opened a moment ago may not know them yet, and would then send into the void).
MATCH_WAIT_S = 0.5


def estop_id() -> str:
    """A control id (protocol v2: 1-64 chars of [A-Za-z0-9_.:-]) unique to this e-stop."""
    return f"estop-{int(time.time() * 1000)}-{secrets.token_hex(4)}"


def send_estop(session, swarm: str, robot: str | None = None) -> str:
    """E-stop every robot of `swarm` (or one `robot`); returns the control id sent."""
    keys.check_id("swarm", swarm)
    if robot is not None:
        keys.check_id("robot", robot)
    key = keys.control(swarm) if robot is None else keys.robot_control(swarm, robot)
    cid = estop_id()
    payload = pack("control", {"cmd": "estop", "t": time.time(), "params": {}, "id": cid})
    pub = session.declare_publisher(key, encoding=MSGPACK, congestion_control=zenoh.CongestionControl.BLOCK,
                                    priority=zenoh.Priority.REAL_TIME, express=True)
    try:
        deadline = time.monotonic() + MATCH_WAIT_S
        while not pub.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)
        pub.put(payload)
    finally:
        pub.undeclare()
    return cid
