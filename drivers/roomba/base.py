"""The Roomba / Create 2 base as a device: baud probing, mode control, a sensor stream read by the
SerialDevice reader thread, wrap-safe odometry, Drive Direct with limits, safety stops, and
identification for bring-up.

Safety: on a bump, wheel drop, cliff, a dropped OI mode or a serial error the reader thread sends
zero wheel speeds at once (it does not wait for the agent's next cycle) and the hazard shows in
`faults`. While a hazard is active drive() is refused, except that during a bump alone the robot
may back away (v <= 0). In Safe mode the robot itself drops to Passive on a cliff or wheel drop;
once the hazard clears the driver sends Safe (or Full) again, at most once a second.

Every (re)connection runs the whole setup: find the baud (the rate found last is tried first),
Start, Safe/Full, Drive Direct 0, 0, Stream.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from swarmd.errors import DriverFault
from drivers.device import SerialDevice
from drivers.roomba import oi
from drivers.roomba.odometry import EncoderOdometry, Geometry, body_speeds, wheel_speeds
from drivers.roomba.packets import decode_reply, reply_length
from drivers.roomba.stream import StreamParser

#: Streamed every 15 ms: 35 bytes a frame, well under the 172 that fit at 115200 baud.
STREAM_IDS = (7, 9, 10, 11, 12, 21, 22, 23, 25, 26, 35, 43, 44)
PROBE_IDS = (35, 22)  # OI mode and battery voltage: a reply must look like a robot's
BAUD_CANDIDATES = (115200, 57600, 19200)
CLIFFS = ("cliff_left", "cliff_front_left", "cliff_front_right", "cliff_right")
HAZARDS = ("bump", "wheel_drop", "cliff", "mode_lost")
CHARGING = {0: "not_charging", 1: "reconditioning", 2: "full_charging", 3: "trickle_charging",
            4: "waiting", 5: "fault"}
MOVE_SPEED_MPS = 0.05
MOVE_SECONDS = 1.0


@dataclass
class BaseState:
    t: float = 0.0  # host monotonic time of the newest frame
    frames: int = 0
    values: dict = field(default_factory=dict)
    pose: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    faults: tuple[str, ...] = ()
    mode: int | None = None


@dataclass(frozen=True)
class RoombaIdentity:
    """What `identify()` read from the robot (the `roomba` part of `swarm probe`)."""

    port: str
    baud: int
    oi_mode: str
    battery_voltage_v: float
    current_a: float
    charge_mah: int
    capacity_mah: int
    charging_state: str
    bumps: dict
    wheel_drops: dict
    cliffs: dict
    encoder_counts: dict
    hint: str | None = None  # what to set in the config, when the reply shows a known quirk

    def as_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if v is not None}


def battery_of(values: dict) -> dict:
    """Battery fields of a sensor reply or frame: voltage, current, charge, capacity, percent,
    charging state."""
    cap = values["capacity_mah"]
    return {"voltage_v": values["voltage_v"], "current_a": values["current_a"],
            "charge_mah": values["charge_mah"], "capacity_mah": cap,
            "percent": round(100.0 * values["charge_mah"] / cap, 1) if cap > 0 else None,
            "charging_state": CHARGING.get(values["charging_state"], str(values["charging_state"]))}


class RoombaBase(SerialDevice):
    def __init__(self, port: str, baud: int | None = None, model: str = "create2",
                 geometry: Geometry = Geometry(), v_max_mps: float = 0.3, mode: str = "safe",
                 mode_report_offset: int = 0, stale_after_s: float = 0.5, probe_timeout_s: float = 0.6,
                 initial_pose=(0.0, 0.0, 0.0)):
        super().__init__(port, "roomba", baud or BAUD_CANDIDATES[0], stale_after_s)
        self.configured_baud = baud  # None: probe the candidates
        self.baud = baud  # the rate in use once found
        self.model = model
        self.geometry = geometry
        self.v_max = min(float(v_max_mps), oi.MAX_WHEEL_MM_S / 1000.0)
        self.mode_name = mode
        self.target_mode = oi.Mode.FULL if mode == "full" else oi.Mode.SAFE
        self.mode_report_offset = mode_report_offset
        self.probe_timeout_s = probe_timeout_s
        self.parser = StreamParser(STREAM_IDS)
        self.odometry = EncoderOdometry(geometry, initial_pose)
        self.probe_info: dict = {}
        self._velocity = np.zeros(2)
        self._frames = 0
        self._hazards: tuple[str, ...] = ()
        self._latched: set[str] = set()
        self._last_mode_resend = 0.0
        self._wheels_moving = False
        self.safety_stops = 0

    # ------------------------------------------------------------ connection
    def _rates(self) -> tuple[int, ...]:
        if self.configured_baud:
            return (self.configured_baud,)
        if self.baud:  # a robot that kept its rate answers at once; one that lost power is back at 115200
            return (self.baud,) + tuple(r for r in BAUD_CANDIDATES if r != self.baud)
        return BAUD_CANDIDATES

    def probe_baud(self) -> int:
        """Find the robot's bit rate: Start + Query List at each candidate until a sane reply."""
        rates = self._rates()
        for rate in rates:
            self.transport.set_baudrate(rate)
            reply = self._query(PROBE_IDS)
            if reply is not None:
                mode = reply["oi_mode"] - self.mode_report_offset
                # 4 is plausible too: some Roomba 6xx report the mode one too high
                if 0 <= mode <= 4 and 5.0 <= reply["voltage_v"] <= 25.0:
                    self.probe_info = {"baud": rate, "oi_mode": oi.mode_name(mode), "voltage_v": reply["voltage_v"]}
                    self.baud = rate
                    return rate
        tried = ", ".join(str(r) for r in rates)
        raise DriverFault("serial:roomba", f"no reply from the robot on {self.port} at {tried} baud: "
                          f"it is asleep or off (press Clean/Power, or pulse BRC), the cable is not "
                          f"plugged into the robot, or the baud is wrong (a 19200 reset sticks until "
                          f"the battery is removed)")

    def _query(self, ids) -> dict | None:
        """Start, pause any old stream, drain, Query List; the decoded reply or None."""
        t = self.transport
        t.write(oi.start() + oi.pause_resume_stream(False))
        t.drain(quiet_s=0.05, max_s=0.3)
        t.write(oi.query_list(ids))
        want = reply_length(ids)
        got = bytearray()
        end = time.monotonic() + self.probe_timeout_s
        while len(got) < want and time.monotonic() < end:
            got += t.read()
        if len(got) != want:
            return None  # nothing, a partial reply, or extra bytes: not a clean answer
        return decode_reply(ids, bytes(got))

    def query(self, ids) -> dict:
        """A one-off Query List outside streaming (bring-up); raises DriverFault on no reply."""
        reply = self._query(ids)
        if reply is None:
            raise DriverFault("serial:roomba", f"no reply to Query List {list(ids)} on {self.port}")
        return reply

    def _take_control(self) -> bytes:
        return oi.full() if self.target_mode == oi.Mode.FULL else oi.safe()

    def on_link(self) -> None:
        self.parser = StreamParser(STREAM_IDS)

    def on_lost(self) -> None:
        self._hazards = ()  # unknown until the next frame; serial:roomba stops the wheels meanwhile

    def setup(self) -> None:
        """Find the baud, take control (Safe/Full) with the wheels stopped, start the sensor stream."""
        self.probe_baud()
        self.transport.write(oi.start())
        time.sleep(0.02)
        self.transport.write(self._take_control())
        time.sleep(0.02)
        self.transport.write(oi.drive_direct(0, 0))
        self.transport.write(oi.stream(STREAM_IDS))

    def identify(self) -> RoombaIdentity:
        """Open the port, find the baud, read every streamed sensor once, close. Takes no control:
        the probe's Start leaves the robot in Passive. Raises DriverFault with what to check."""
        if self._running:
            raise DriverFault("roomba", "identify() needs the port to itself (close() the device first)")
        self.transport.open()
        try:
            rate = self.probe_baud()
            v = self.query(STREAM_IDS)
        finally:
            self.transport.close()
        mode = v["oi_mode"] - self.mode_report_offset
        bat = battery_of(v)
        hint = None
        if mode in (2, 4):  # right after Start the robot is Passive (1)
            hint = ("the OI mode reads one too high right after Start (a Roomba 6xx bug): "
                    "set driver.roomba.mode_report_offset = 1")
        return RoombaIdentity(
            port=self.port, baud=rate, oi_mode=oi.mode_name(mode),
            battery_voltage_v=round(bat["voltage_v"], 3), current_a=round(bat["current_a"], 3),
            charge_mah=bat["charge_mah"], capacity_mah=bat["capacity_mah"], charging_state=bat["charging_state"],
            bumps={"left": v["bump_left"], "right": v["bump_right"]},
            wheel_drops={"left": v["wheel_drop_left"], "right": v["wheel_drop_right"]},
            cliffs={c.removeprefix("cliff_"): bool(v[c]) for c in CLIFFS},
            encoder_counts={"left": v["left_encoder_counts"], "right": v["right_encoder_counts"]},
            hint=hint)

    # ------------------------------------------------------------ motion
    def stop(self) -> None:
        """Zero wheel speeds now. Never raises; safe from any thread."""
        try:
            if self.transport.is_open:
                self.transport.write(oi.drive_direct(0, 0))
        except DriverFault:
            pass
        self._wheels_moving = False

    def drive(self, v: float, omega: float) -> tuple[int, int]:
        """Drive Direct for a body command, clipped to v_max per wheel; returns (right, left) mm/s."""
        hazards = self.faults()
        if hazards:
            if set(hazards) == {"bump"}:
                v = min(v, 0.0)  # back away from what we hit, never push on
            else:
                self.stop()
                return 0, 0
        left, right = wheel_speeds(float(v), float(omega), self.geometry.wheel_base_m, self.v_max)
        r_mm = int(np.clip(round(right * 1000.0), -oi.MAX_WHEEL_MM_S, oi.MAX_WHEEL_MM_S))
        l_mm = int(np.clip(round(left * 1000.0), -oi.MAX_WHEEL_MM_S, oi.MAX_WHEEL_MM_S))
        self.transport.write(oi.drive_direct(r_mm, l_mm))
        self._wheels_moving = bool(r_mm or l_mm)
        return r_mm, l_mm

    def move_test(self, speed_mps: float = MOVE_SPEED_MPS, seconds: float = MOVE_SECONDS) -> dict:
        """Bring-up check on an open base: forwards then back at `speed_mps` for `seconds` each,
        stopping at once on any hazard. Returns the odometry travelled (the `move` part of
        `swarm probe --move`)."""
        t0 = time.monotonic()
        while self.state().frames < 2:
            if time.monotonic() - t0 > 1.0:
                raise DriverFault("serial:roomba", "no sensor stream after entering Safe mode")
            time.sleep(0.02)
        start = self.state().pose.copy()
        out = {"ok": True}
        for label, v in (("forward", speed_mps), ("back", -speed_mps)):
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                faults = set(self.faults()) - {"stale:roomba"}
                if faults:
                    self.stop()
                    out.update(ok=False, stopped_by=sorted(faults), during=label)
                    break
                self.drive(v, 0.0)
                time.sleep(0.05)
            self.stop()
            if not out["ok"]:
                break
            p = self.state().pose
            out[f"{label}_odometry_m"] = round(float(math.hypot(*(p[:2] - start[:2]))), 4)
            time.sleep(0.3)
        end = self.state().pose
        out["final_offset_m"] = round(float(math.hypot(*(end[:2] - start[:2]))), 4)
        return out

    # ------------------------------------------------------------ reading
    def on_data(self, data: bytes, now: float) -> None:
        for frame in self.parser.feed(data):
            self._on_frame(frame.values, now)

    def _on_frame(self, values: dict, now: float) -> None:
        d, dth = self.odometry.update(values["left_encoder_counts"], values["right_encoder_counts"])
        hazards = []
        if values["bump_left"] or values["bump_right"]:
            hazards.append("bump")
        if values["wheel_drop_left"] or values["wheel_drop_right"]:
            hazards.append("wheel_drop")
        if any(values[c] for c in CLIFFS):
            hazards.append("cliff")
        mode = values["oi_mode"] - self.mode_report_offset
        if mode < self.target_mode:
            hazards.append("mode_lost")
            if (not {"cliff", "wheel_drop"} & set(hazards) and mode >= oi.Mode.PASSIVE
                    and now - self._last_mode_resend > 1.0):
                self._last_mode_resend = now
                try:
                    self.transport.write(self._take_control())
                except DriverFault:
                    pass
        new = tuple(hazards)
        fresh = bool(set(new) - set(self._hazards))
        # Publish the hazard before stopping, so that a drive() racing in from another thread
        # after the stop is already refused.
        self._hazards = new
        self._latched.update(new)  # a 15 ms bump must still show in the next observation
        if fresh:
            self.stop()  # first thing: stop the wheels
            self.safety_stops += 1
        prev_t = self.sample_time()
        dt = now - prev_t if prev_t is not None else 0.0
        if dt > 0:
            a = min(1.0, dt / 0.1)  # ~0.1 s smoothing of the 0.44 mm/tick quantisation
            self._velocity = (1 - a) * self._velocity + a * np.array([d / dt, dth / dt])
        self._frames += 1
        self.publish(BaseState(now, self._frames, values, self.odometry.pose.copy(), self._velocity.copy(),
                               (), mode), now)

    def take_faults(self, now: float | None = None) -> tuple[str, ...]:
        """Active faults plus hazards that came and went since the last call (then forgotten)."""
        out = self.faults(now, latched=True)
        self._latched = set()
        return out

    def faults(self, now: float | None = None, latched: bool = False) -> tuple[str, ...]:
        out = list(self._hazards)
        if latched:
            out += [h for h in HAZARDS if h in self._latched and h not in out]
        return tuple(out) + super().faults(now)

    def state(self) -> BaseState:
        """A copy of the newest frame's state (zeros before the first), with the active faults."""
        st = self.latest()
        if st is None:
            snap = BaseState(pose=self.odometry.pose.copy())
        else:
            snap = BaseState(st.t, st.frames, dict(st.values), st.pose.copy(), st.velocity.copy(), (), st.mode)
        snap.faults = self.faults()
        return snap

    def battery(self) -> dict:
        """The newest frame's battery fields ({} before the first frame)."""
        st = self.latest()
        return battery_of(st.values) if st is not None else {}

    def goodbye(self) -> None:
        """Stop the stream and send Start: the robot is left in Passive (it charges and may sleep)."""
        self.transport.write(oi.pause_resume_stream(False) + oi.start())

    def close(self) -> None:
        """Stop the wheels, stop the stream, leave the robot in Passive. Idempotent."""
        self.stop()
        super().close()


def wheels_to_body(right_mm_s: int, left_mm_s: int, wheel_base_m: float) -> tuple[float, float]:
    return body_speeds(left_mm_s / 1000.0, right_mm_s / 1000.0, wheel_base_m)
