"""The gas ADC bridge as a device: a reader thread turning sample lines into Rs, Rs/R0 and detection."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from swarmd.driver import DriverFault
from drivers.gas import protocol, sensors
from drivers.gas.detector import GasDetector
from drivers.transport import SerialTransport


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


class GasBridge:
    def __init__(self, port: str, channels: list[Channel], drop: float = 0.25, confirm: int = 3,
                 baseline_tau_s: float = 300.0, warmup_s: float = 0.0, rate_hz: int = 10,
                 baudrate: int = 115200, reply_timeout_s: float = 2.0):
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
        self.transport = SerialTransport(port, "gas", baudrate)
        self.parser = protocol.GasLineParser()
        self.ident: protocol.BridgeId | None = None
        self._latest: GasReading | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.fault: str | None = None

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
    def open(self) -> None:
        self.transport.open()
        self.transport.reset_input()
        self.ident = self.identify()
        if self.ident.channels < len(self.channels):
            self.transport.close()
            raise DriverFault("gas", f"bridge {self.ident.name} has {self.ident.channels} channels, "
                              f"config names {len(self.channels)}")
        self.request(protocol.cmd_rate(self.rate_hz), "RATE")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="gas-reader", daemon=True)
        self._thread.start()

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

    def identify(self) -> protocol.BridgeId:
        return self.request(protocol.cmd_id(), "ID")

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.transport.read()
            except DriverFault as exc:
                self.fault = exc.cause
                self._reconnect()
                continue
            for ev in self.parser.feed(data):
                if isinstance(ev, protocol.GasSample):
                    try:
                        reading = self.reading_from(ev, time.monotonic())
                    except DriverFault:
                        self.parser.bad_lines += 1
                        continue
                    with self._lock:
                        self._latest = reading

    def _reconnect(self) -> None:
        self.transport.close()
        while not self._stop.wait(0.2):
            if not self.transport.exists():
                continue
            try:
                self.transport.open()
                self.transport.write(protocol.cmd_go())
                self.fault = None
                return
            except DriverFault:
                self.transport.close()

    def latest(self) -> GasReading | None:
        with self._lock:
            return self._latest

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        self.transport.close()
