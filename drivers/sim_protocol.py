"""The lockstep wire format between the sim server (sim/server.py) and the sim driver.

Observation (server -> robot, key sim/<swarm>/robots/<robot>/obs), a msgpack map:
    v=1, tick:int, t:float (s), pose:[x,y,theta], velocity:[v,omega], wind:[u,v] (world frame),
    gas:float, detection:bool, swarm_size:int, faults:[str], ranges: bytes (float32 LE, inf = no
    return), angle_min:float, angle_step:float (robot frame, rad; beam i at angle_min + i*angle_step),
    epoch:int (changes whenever the world's roster does), members:[str] (optional: the roster, sent
    in a robot's first observation of each epoch; the robots the lockstep barrier waits for)
Command (robot -> server, key sim/<swarm>/robots/<robot>/cmd):
    v=1, robot:str, tick:int (the observation it answers), lin:float (m/s), ang:float (rad/s),
    optional: prime:bool (answers a priming observation: the robot's subscriptions are in place),
    heard:int (peers' states of this tick the robot received), near:int (of them, within Delta_d)
The census (server -> every robot, key sim/<swarm>/census) is a swarm message (swarmd/messages.py):
the agent's lockstep barrier reads it.

Both sides validate what they receive; a bad message raises BadMessage and is counted, never fatal.
"""

from __future__ import annotations

import math

import numpy as np

from swarmd.driver import Command, Observation
from swarmd.errors import BadMessage
from swarmd.keys import ID_PATTERN
from swarmd.messages import field_bool, field_int, field_num, field_robot, field_vec, pack, unpack_map

MAX_BEAMS = 4096


def wire_beams(angles) -> tuple[float, float]:
    """(angle_min, angle_step) of a scan's beam angles, as the observation carries them."""
    angles = np.asarray(angles, dtype=float).reshape(-1)
    angle_min = float(angles[0]) if angles.size else 0.0
    angle_step = float((angles[-1] - angles[0]) / (angles.size - 1)) if angles.size > 1 else 0.0
    return angle_min, angle_step


def beam_angles(angle_min: float, angle_step: float, beams: int) -> np.ndarray:
    """The beam angles a robot reconstructs from (angle_min, angle_step) and the beam count."""
    return angle_min + angle_step * np.arange(beams)


def received_angles(angles) -> np.ndarray:
    """The beam angles a robot holds after the wire: what the batch engine hands the brain, so
    that it sees exactly what an agent behind the lockstep protocol sees."""
    angles = np.asarray(angles, dtype=float).reshape(-1)
    return beam_angles(*wire_beams(angles), angles.size)


def received_ranges(ranges) -> np.ndarray:
    """Ranges after the wire's float32 (the world already reports float32 values: unchanged)."""
    return np.asarray(ranges, dtype="<f4").astype(float)


#: the most robots a roster may list
MAX_MEMBERS = 4096


def encode_obs(obs: Observation, members: list[str] | None = None, epoch: int = 0, prime: bool = False) -> bytes:
    ranges = np.asarray(obs.ranges, dtype="<f4").reshape(-1)
    angle_min, angle_step = wire_beams(obs.range_angles)
    body = {
        "tick": int(obs.tick),
        "t": float(obs.t),
        "pose": [float(x) for x in obs.pose],
        "velocity": [float(x) for x in obs.velocity],
        "wind": [float(x) for x in obs.wind],
        "gas": float(obs.gas),
        "detection": bool(obs.detection),
        "swarm_size": int(obs.swarm_size or 0),
        "faults": list(obs.faults),
        "ranges": ranges.tobytes(),
        "angle_min": angle_min,
        "angle_step": angle_step,
        "epoch": int(epoch),
    }
    if members is not None:
        body["members"] = list(members)
    if prime:
        body["prime"] = True
    return pack("sim_obs", body)


def decode_obs(payload: bytes) -> Observation:
    d = unpack_map(payload, "sim_obs")
    raw = d.get("ranges", b"")
    if not isinstance(raw, (bytes, bytearray)) or len(raw) % 4 or len(raw) // 4 > MAX_BEAMS:
        raise BadMessage("bad_field", "ranges must be float32 bytes")
    ranges = np.frombuffer(raw, dtype="<f4").astype(float)
    if np.any(np.isnan(ranges)) or np.any(ranges < 0):
        raise BadMessage("bad_field", "ranges hold NaN or negative values")
    angle_min = field_num(d, "angle_min")
    angle_step = field_num(d, "angle_step")
    faults = d.get("faults", [])
    if not isinstance(faults, list) or len(faults) > 16 or not all(isinstance(f, str) and len(f) < 64 for f in faults):
        raise BadMessage("bad_field", "faults must be a short list of strings")
    extra: dict = {"epoch": field_int(d, "epoch", required=False, default=0, lo=0)}
    if field_bool(d, "prime", required=False, default=False):
        extra["prime"] = True
    if "members" in d:
        members = d["members"]
        if not isinstance(members, list) or len(members) > MAX_MEMBERS or not all(
                isinstance(m, str) and ID_PATTERN.match(m) for m in members):
            raise BadMessage("bad_field", "members must be a list of robot ids")
        extra["members"] = tuple(members)
    return Observation(
        t=field_num(d, "t"),
        pose=np.array(field_vec(d, "pose", 3)),
        velocity=np.array(field_vec(d, "velocity", 2)),
        wind=np.array(field_vec(d, "wind", 2)),
        gas=field_num(d, "gas"),
        detection=field_bool(d, "detection"),
        ranges=ranges,
        range_angles=beam_angles(angle_min, angle_step, ranges.size),
        faults=tuple(faults),
        tick=field_int(d, "tick", lo=0),
        swarm_size=field_int(d, "swarm_size", lo=0),
        extra=extra,
    )


def encode_cmd(robot: str, tick: int, cmd: Command, *, prime: bool = False, heard: int | None = None,
               near: int | None = None) -> bytes:
    lin, ang = float(cmd.v), float(cmd.omega)
    if not (math.isfinite(lin) and math.isfinite(ang)):
        lin, ang = 0.0, 0.0  # never put a non-finite speed on the wire
    body = {"robot": robot, "tick": int(tick), "lin": lin, "ang": ang}
    if prime:
        body["prime"] = True
    if heard is not None:
        body["heard"] = int(heard)
    if near is not None:
        body["near"] = int(near)
    return pack("sim_cmd", body)


def decode_cmd(payload: bytes) -> tuple[str, int, Command]:
    robot, tick, cmd, _extra = decode_cmd_extra(payload)
    return robot, tick, cmd


def decode_cmd_extra(payload: bytes) -> tuple[str, int, Command, dict]:
    """decode_cmd and the command's optional fields: prime, heard, near."""
    d = unpack_map(payload, "sim_cmd")
    extra = {"prime": field_bool(d, "prime", required=False, default=False)}
    for name in ("heard", "near"):
        v = field_int(d, name, required=False, default=None, lo=0)
        if v is not None:
            extra[name] = v
    return field_robot(d), field_int(d, "tick", lo=0), Command(field_num(d, "lin"), field_num(d, "ang")), extra


__all__ = ["beam_angles", "decode_cmd", "decode_cmd_extra", "decode_obs", "encode_cmd", "encode_obs",
           "received_angles", "received_ranges", "wire_beams"]
