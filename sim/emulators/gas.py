"""Gas ADC bridge emulator: speaks the gas_bridge line protocol with readings from the sim plume.

Each channel maps the concentration at the robot (sim units) to Rs with the sensor-model curve
Rs = R_air (1 + c / c_scale)^-b (drivers.gas.sensors), then to the load-resistor voltage and to
10-bit ADC counts against a 5 V reference, like the Arduino firmware.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from drivers.gas import protocol, sensors
from sim.emulators.pty import PtyDevice


@dataclass(frozen=True)
class EmulatedChannel:
    name: str = "tgs2620"
    model: str = "tgs2620"
    r_load_ohm: float = 10e3
    v_supply: float = 5.0
    r_air_ohm: float = 20e3
    c_scale: float = 0.05  # sim concentration at which Rs/R0 = 2^-b (about 0.7)


class GasBridgeEmulator(PtyDevice):
    name = "gas"
    tick_period_s = 0.01
    FIRMWARE = "emu-1.0"
    FULL = 1023
    VREF_MV = 5000

    def __init__(self, channels=(EmulatedChannel(),), rate_hz: int = 10, link_dir=None, seed: int = 0,
                 noise_counts: float = 0.0):
        self.channels = list(channels)
        self.rate_hz = rate_hz
        self.streaming = True
        self.concentration = 0.0
        self.noise_counts = noise_counts
        self._rng = np.random.default_rng(seed)
        self._seq = 0
        self._t0 = time.monotonic()
        self._next = 0.0
        self._inbuf = bytearray()
        self.lines_sent = 0
        super().__init__(link_dir, baudrate=None)

    def set_concentration(self, c: float) -> None:
        self.concentration = max(float(c), 0.0)

    def counts(self) -> list[int]:
        out = []
        for ch in self.channels:
            b = sensors.model(ch.model).exponent_b
            rs = ch.r_air_ohm * sensors.ratio_from_concentration(self.concentration, ch.c_scale, b)
            v = sensors.vout_from_rs(rs, ch.r_load_ohm, ch.v_supply)
            c = float(v) / (self.VREF_MV / 1000.0) * self.FULL
            if self.noise_counts:
                c += self._rng.normal(0.0, self.noise_counts)
            out.append(int(np.clip(round(c), 0, self.FULL)))
        return out

    def on_bytes(self, data: bytes) -> None:
        self._inbuf += data
        while b"\n" in self._inbuf:
            line, _, rest = bytes(self._inbuf).partition(b"\n")
            self._inbuf = bytearray(rest)
            self._command(line.strip().decode("ascii", errors="replace"))

    def _command(self, line: str) -> None:
        if not line:
            return
        word, _, arg = line.partition(" ")
        if word == "ID":
            self.write(protocol.encode_id("gas_bridge", self.FIRMWARE, len(self.channels), self.rate_hz))
        elif word == "RATE":
            if arg.isdigit() and protocol.RATE_RANGE[0] <= int(arg) <= protocol.RATE_RANGE[1]:
                self.rate_hz = int(arg)
                self.write(protocol.encode_ok("RATE"))
            else:
                self.write(protocol.encode_err("bad rate"))
        elif word == "STOP":
            self.streaming = False
            self.write(protocol.encode_ok("STOP"))
        elif word == "GO":
            self.streaming = True
            self.write(protocol.encode_ok("GO"))
        else:
            self.write(protocol.encode_err("unknown command"))

    def tick(self, now: float) -> None:
        if not self.streaming or now < self._next:
            return
        self._next = max(self._next + 1.0 / self.rate_hz, now)
        ms = int((now - self._t0) * 1000)
        self.write(protocol.encode_sample(self._seq, ms, self.FULL, self.VREF_MV, self.counts()))
        self._seq += 1
        self.lines_sent += 1

    def on_unplug(self) -> None:
        self._inbuf.clear()
        self.streaming = True
