"""The Roomba / Create 2 base as a device: baud probing, mode control, a sensor stream read by a
thread, wrap-safe odometry, Drive Direct with limits, and safety stops.

Safety: on a bump, wheel drop, cliff, a dropped OI mode or a serial error the reader thread sends
zero wheel speeds at once (it does not wait for the agent's next cycle) and the hazard shows in
`faults`. While a hazard is active act() is refused, except that during a bump alone the robot may
back away (v <= 0). In Safe mode the robot itself drops to Passive on a cliff or wheel drop; once
the hazard clears the driver sends Safe (or Full) again, at most once a second.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from swarmd.driver import DriverFault
from drivers.roomba import oi
from drivers.roomba.odometry import EncoderOdometry, Geometry, body_speeds, wheel_speeds
from drivers.roomba.packets import decode_reply, reply_length
from drivers.roomba.stream import StreamParser
from drivers.transport import SerialTransport

#: Streamed every 15 ms: 35 bytes a frame, well under the 172 that fit at 115200 baud.
STREAM_IDS = (7, 9, 10, 11, 12, 21, 22, 23, 25, 26, 35, 43, 44)
PROBE_IDS = (35, 22)  # OI mode and battery voltage: a reply must look like a robot's
BAUD_CANDIDATES = (115200, 57600, 19200)
CLIFFS = ("cliff_left", "cliff_front_left", "cliff_front_right", "cliff_right")
CHARGING = {0: "not_charging", 1: "reconditioning", 2: "full_charging", 3: "trickle_charging",
            4: "waiting", 5: "fault"}


@dataclass
class BaseState:
    t: float = 0.0  # host monotonic time of the newest frame
    frames: int = 0
    values: dict = field(default_factory=dict)
    pose: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    faults: tuple[str, ...] = ()
    mode: int | None = None


class RoombaBase:
    def __init__(self, port: str, baud: int | None = None, model: str = "create2",
                 geometry: Geometry = Geometry(), v_max_mps: float = 0.3, mode: str = "safe",
                 mode_report_offset: int = 0, stale_after_s: float = 0.5, probe_timeout_s: float = 0.6,
                 initial_pose=(0.0, 0.0, 0.0)):
        self.port = port
        self.baud = baud
        self.model = model
        self.geometry = geometry
        self.v_max = min(float(v_max_mps), oi.MAX_WHEEL_MM_S / 1000.0)
        self.mode_name = mode
        self.target_mode = oi.Mode.FULL if mode == "full" else oi.Mode.SAFE
        self.mode_report_offset = mode_report_offset
        self.stale_after_s = stale_after_s
        self.probe_timeout_s = probe_timeout_s
        self.transport = SerialTransport(port, "roomba", baud or BAUD_CANDIDATES[0])
        self.parser = StreamParser(STREAM_IDS)
        self.odometry = EncoderOdometry(geometry, initial_pose)
        self.probe_info: dict = {}
        self._state = BaseState(pose=self.odometry.pose.copy())
        self._lock = threading.Lock()
        self._stop_evt = threading.Event()
        self._thread: threading.Thread | None = None
        self._hazards: tuple[str, ...] = ()
        self._latched: set[str] = set()
        self._serial_fault = False
        self._last_mode_resend = 0.0
        self._last_frame_t: float | None = None
        self._wheels_moving = False
        self.safety_stops = 0

    # ------------------------------------------------------------ connection
    def probe_baud(self) -> int:
        """Find the robot's bit rate: Start + Query List at each candidate until a sane reply."""
        rates = (self.baud,) if self.baud else BAUD_CANDIDATES
        for rate in rates:
            self.transport.set_baudrate(rate)
            reply = self._query(PROBE_IDS)
            if reply is not None:
                mode = reply["oi_mode"] - self.mode_report_offset
                # 4 is plausible too: some Roomba 6xx report the mode one too high
                if 0 <= mode <= 4 and 5.0 <= reply["voltage_v"] <= 25.0:
                    name = oi.Mode(mode).name.lower() if mode <= 3 else f"unknown ({mode})"
                    self.probe_info = {"baud": rate, "oi_mode": name, "voltage_v": reply["voltage_v"]}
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

    def connect(self) -> None:
        """Open the port, find the baud, take control (Safe/Full) and start the sensor stream."""
        self.transport.open()
        try:
            rate = self.probe_baud()
            self.baud = rate
            self.transport.write(oi.start())
            time.sleep(0.02)
            self.transport.write(oi.full() if self.target_mode == oi.Mode.FULL else oi.safe())
            time.sleep(0.02)
            self.transport.write(oi.drive_direct(0, 0))
            self.transport.write(oi.stream(STREAM_IDS))
        except DriverFault:
            self.transport.close()
            raise

    def open(self) -> None:
        self.connect()
        self._stop_evt.clear()
        self._thread = threading.Thread(target=self._run, name="roomba-reader", daemon=True)
        self._thread.start()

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

    # ------------------------------------------------------------ reading
    def _run(self) -> None:
        while not self._stop_evt.is_set():
            try:
                data = self.transport.read()
            except DriverFault:
                self._on_serial_error()
                continue
            now = time.monotonic()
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
                    self.transport.write(oi.full() if self.target_mode == oi.Mode.FULL else oi.safe())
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
        with self._lock:
            st = self._state
            dt = now - st.t if st.frames else 0.0
            if dt > 0:
                a = min(1.0, dt / 0.1)  # ~0.1 s smoothing of the 0.44 mm/tick quantisation
                st.velocity = (1 - a) * st.velocity + a * np.array([d / dt, dth / dt])
            st.t = now
            st.frames += 1
            st.values = values
            st.pose = self.odometry.pose.copy()
            st.mode = mode
        self._last_frame_t = now
        self._serial_fault = False

    def _on_serial_error(self) -> None:
        self._serial_fault = True
        self.transport.close()
        while not self._stop_evt.wait(0.3):
            if not self.transport.exists():
                continue
            try:
                self.transport.open()
                self.transport.write(oi.start())
                self.transport.write(oi.full() if self.target_mode == oi.Mode.FULL else oi.safe())
                self.transport.write(oi.drive_direct(0, 0))
                self.transport.write(oi.stream(STREAM_IDS))
                self.parser = StreamParser(STREAM_IDS)
                return
            except DriverFault:
                self.transport.close()

    def take_faults(self, now: float | None = None) -> tuple[str, ...]:
        """Active faults plus hazards that came and went since the last call (then forgotten)."""
        out = self.faults(now, latched=True)
        self._latched = set()
        return out

    def faults(self, now: float | None = None, latched: bool = False) -> tuple[str, ...]:
        out = list(self._hazards)
        if latched:
            out += [h for h in ("bump", "wheel_drop", "cliff", "mode_lost") if h in self._latched and h not in out]
        if self._serial_fault:
            out.append("serial:roomba")
        now = time.monotonic() if now is None else now
        if self._last_frame_t is None or now - self._last_frame_t > self.stale_after_s:
            out.append("stale:roomba")
        return tuple(out)

    def state(self) -> BaseState:
        with self._lock:
            st = self._state
            snap = BaseState(st.t, st.frames, dict(st.values), st.pose.copy(), st.velocity.copy(),
                             (), st.mode)
        snap.faults = self.faults()
        return snap

    def battery(self) -> dict:
        v = self.state().values
        if not v:
            return {}
        return {"voltage_v": v["voltage_v"], "current_a": v["current_a"], "charge_mah": v["charge_mah"],
                "capacity_mah": v["capacity_mah"],
                "charging_state": CHARGING.get(v["charging_state"], str(v["charging_state"]))}

    def close(self) -> None:
        """Stop the wheels, stop the stream, leave the robot in Passive (it charges and may sleep)."""
        self.stop()
        self._stop_evt.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        try:
            if self.transport.is_open:
                self.transport.write(oi.pause_resume_stream(False) + oi.start())
        except DriverFault:
            pass
        self.transport.close()


def wheels_to_body(right_mm_s: int, left_mm_s: int, wheel_base_m: float) -> tuple[float, float]:
    return body_speeds(left_mm_s / 1000.0, right_mm_s / 1000.0, wheel_base_m)
