"""The gas ADC bridge as a device: the SerialDevice reader thread turns sample lines into Rs,
Rs/R0 and detection; identification for bring-up.

setup() (at every (re)connection): flush the input, ID (the bridge must have at least the
configured channels), RATE, GO.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from swarmd.errors import DriverFault
from drivers.device import SerialDevice
from drivers.gas import protocol, sensors
from drivers.gas.detector import GasDetector


@dataclass(frozen=True)
class Channel:
    name: str
    model: str = "tgs2620"
    r_load_ohm: float = 10e3
    v_supply: float = 5.0
    wiring: str = "load"
    r0_ohm: float | None = None  # clean-air resistance from calibration; None = learn it


@dataclass
class GasReading:
    t: float  # host monotonic time of arrival
    seq: int
    volts: np.ndarray
    rs_ohm: np.ndarray
    rs_r0: np.ndarray  # Rs / R0 against the tracked baseline (1 in clean air)
    response: np.ndarray  # Rbase/Rs - 1 per channel
    detected: bool
    warming_up: bool
    out_of_range: tuple[str, ...] = field(default=())

    @property
    def gas(self) -> float:
        """The scalar the agent sees: the strongest channel response."""
        return float(np.max(self.response)) if self.response.size else 0.0


@dataclass(frozen=True)
class GasIdentity:
    """What `identify()` read from the bridge (the `gas` part of `swarm probe`): its ID reply and
    one sample set per configured channel, against R0 from calibration or the model's typical R0."""

    port: str
    bridge: str
    firmware: str
    rate_hz: int
    channels: list[dict]
    bad_lines: int

    def as_dict(self) -> dict:
        return asdict(self)


class GasBridge(SerialDevice):
    def __init__(self, port: str, channels: list[Channel], drop: float = 0.25, confirm: int = 3,
                 baseline_tau_s: float = 300.0, warmup_s: float = 0.0, rate_hz: int = 10,
                 baudrate: int = 115200, reply_timeout_s: float = 2.0, stale_after_s: float = 0.5):
        # a sample is stale after stale_after_s, but never before three sample periods have passed
        super().__init__(port, "gas", baudrate, max(stale_after_s, 3.0 / rate_hz))
        self.channels = list(channels)
        self.models = [sensors.model(c.model, f"driver.gas.channels[{i}].model")
                       for i, c in enumerate(self.channels)]
        for i, (c, m) in enumerate(zip(self.channels, self.models)):
            sensors.check_load(m, c.r_load_ohm, c.v_supply, f"driver.gas.channels[{i}]")
        self.r_load = np.array([c.r_load_ohm for c in self.channels])
        self.v_supply = np.array([c.v_supply for c in self.channels])
        self.wiring_sensor = np.array([c.wiring == "sensor" for c in self.channels])
        r0 = [c.r0_ohm if c.r0_ohm else np.nan for c in self.channels]
        self.detector = GasDetector(len(self.channels), drop, confirm, baseline_tau_s, warmup_s, r0)
        self.rate_hz = rate_hz
        self.reply_timeout_s = reply_timeout_s
        self.parser = protocol.GasLineParser()
        self.ident: protocol.BridgeId | None = None

    # ------------------------------------------------------------ conversions
    def convert(self, sample: protocol.GasSample) -> tuple[np.ndarray, np.ndarray]:
        """(Vout, Rs) of the configured channels. Ratiometric when Vref equals the supply."""
        n = len(self.channels)
        if len(sample.counts) < n:
            raise DriverFault("gas", f"bridge sent {len(sample.counts)} channels, config has {n}")
        volts = sample.ratios[:n] * sample.vref_v
        # Vout against each channel's configured Vc: ratiometric when the ADC reference is Vc.
        rs = np.where(self.wiring_sensor,
                      sensors.rs_from_vout(volts, self.r_load, self.v_supply, "sensor"),
                      sensors.rs_from_vout(volts, self.r_load, self.v_supply, "load"))
        return volts, rs

    def reading_from(self, sample: protocol.GasSample, t: float) -> GasReading:
        volts, rs = self.convert(sample)
        response = self.detector.update(t, rs)
        base = self.detector.baseline
        with np.errstate(invalid="ignore", divide="ignore"):
            rs_r0 = np.where(np.isfinite(base), rs / base, np.nan)
        bad = tuple(c.name for c, m, r in zip(self.channels, self.models, rs)
                    if not m.rs_min_ohm <= r <= m.rs_max_ohm)
        return GasReading(t, sample.seq, volts, rs, rs_r0, response, self.detector.detected,
                          self.detector.warming_up(t), bad)

    # ------------------------------------------------------------ device
    def on_link(self) -> None:
        self.parser = protocol.GasLineParser()

    def setup(self) -> None:
        self.transport.reset_input()
        self.ident = self.request_id()
        if self.ident.channels < len(self.channels):
            raise DriverFault("gas", f"bridge {self.ident.name} has {self.ident.channels} channels, "
                              f"config names {len(self.channels)}")
        self.request(protocol.cmd_rate(self.rate_hz), "RATE")
        self.transport.write(protocol.cmd_go())  # streams after a STOP too; its OK is not waited for

    def request(self, line: bytes, expect: str):
        """Send a command and wait for its reply (ID line, or OK/ERR), dropping samples meanwhile."""
        self.transport.write(line)
        end = time.monotonic() + self.reply_timeout_s
        while time.monotonic() < end:
            for ev in self.parser.feed(self.transport.read()):
                if expect == "ID" and isinstance(ev, protocol.BridgeId):
                    return ev
                if isinstance(ev, protocol.Ack) and ev.command == expect:
                    return ev
                if isinstance(ev, protocol.Refused):
                    raise DriverFault("gas", f"bridge refused {line.strip().decode()}: {ev.reason}")
        raise DriverFault("gas", f"no reply to {line.strip().decode()} within {self.reply_timeout_s:g} s "
                          f"on {self.transport.port}: wrong port or baud, or the bridge is not running the "
                          f"gas_bridge firmware")

    def request_id(self) -> protocol.BridgeId:
        """ID on the open port: the bridge's name, firmware, channel count and rate."""
        return self.request(protocol.cmd_id(), "ID")

    def read_id(self) -> protocol.BridgeId:
        """Open the port, ask ID, close (how many channels has this bridge?)."""
        if self._running:
            raise DriverFault("gas", "read_id() needs the port to itself (close() the device first)")
        self.transport.open()
        try:
            self.transport.reset_input()
            return self.request_id()
        finally:
            self.transport.close()

    def identify(self, timeout_s: float = 2.0) -> GasIdentity:
        """Open the bridge, wait for one sample set, report each configured channel, close.
        Raises DriverFault with what to check."""
        if self._running:
            raise DriverFault("gas", "identify() needs the port to itself (close() the device first)")
        self.open()
        try:
            t_end = time.monotonic() + timeout_s
            while self.latest() is None and time.monotonic() < t_end:
                time.sleep(0.02)
            r = self.latest()
            if r is None:
                raise DriverFault("stale:gas", f"bridge on {self.port} answered ID but sent no samples "
                                  f"within {timeout_s:g} s")
            channels = []
            for i, (c, m) in enumerate(zip(self.channels, self.models)):
                r0, src = (c.r0_ohm, "calibration") if c.r0_ohm else (m.r0_typical_ohm, "typical")
                rs = float(r.rs_ohm[i])
                channels.append({
                    "name": c.name, "model": m.name, "voltage_v": round(float(r.volts[i]), 4),
                    "rs_ohm": round(rs, 1) if math.isfinite(rs) else None,
                    "rs_r0": round(rs / r0, 4) if math.isfinite(rs) else None, "r0_ohm": r0, "r0_source": src,
                    "in_range": c.name not in r.out_of_range})
            return GasIdentity(self.port, self.ident.name, self.ident.firmware, self.ident.rate_hz,
                               channels, self.parser.bad_lines)
        finally:
            self.close()

    def on_data(self, data: bytes, now: float) -> None:
        for ev in self.parser.feed(data):
            if isinstance(ev, protocol.GasSample):
                try:
                    reading = self.reading_from(ev, now)
                except DriverFault:
                    self.parser.bad_lines += 1
                    continue
                self.publish(reading, now)
