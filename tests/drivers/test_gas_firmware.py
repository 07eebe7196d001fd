"""The shipped gas_bridge.ino, built for the host against a stdio Arduino shim, speaks the line
protocol the driver parses (IDs, acks, samples, rate, checksums)."""

import shutil
import subprocess
from pathlib import Path

import pytest

from drivers.gas import protocol

ROOT = Path(__file__).resolve().parents[2]
SKETCH = ROOT / "deploy" / "firmware" / "gas_bridge" / "gas_bridge.ino"
SHIM = Path(__file__).resolve().parent / "firmware_shim"


@pytest.fixture(scope="module")
def firmware(tmp_path_factory):
    cxx = shutil.which("g++") or shutil.which("c++")
    assert cxx, "a C++ compiler (g++) is needed to build the firmware for the host"
    exe = tmp_path_factory.mktemp("fw") / "gas_bridge"
    subprocess.run([cxx, "-std=c++17", "-Wall", "-Werror", "-Wno-unused-function", f"-I{SHIM}", "-x", "c++",
                    str(SKETCH), "-o", str(exe)], check=True, capture_output=True, text=True)
    return exe


def run(exe, stdin: bytes, ms: int, *adc: int):
    out = subprocess.run([str(exe), str(ms), *map(str, adc)], input=stdin, capture_output=True, check=True).stdout
    parser = protocol.GasLineParser()
    return parser.feed(out), parser


def test_firmware_streams_checksummed_samples_at_10hz(firmware):
    events, parser = run(firmware, b"", 1000, 341, 700)
    samples = [e for e in events if isinstance(e, protocol.GasSample)]
    assert parser.bad_lines == 0 and parser.lost_samples == 0
    assert len(samples) == 10 and [s.seq for s in samples] == list(range(10))
    assert [s.device_ms for s in samples] == list(range(0, 1000, 100))
    assert all(s.counts == (341, 700) and s.full_scale == 1023 and s.vref_v == 5.0 for s in samples)


def test_firmware_commands(firmware):
    events, parser = run(firmware, b"STOP\nID\nRATE 0\nRATE 20\nBOGUS\nGO\n", 500, 10, 20)
    assert parser.bad_lines == 0
    assert events[:6] == [protocol.Ack("STOP"), protocol.BridgeId("gas_bridge", "1.0", 2, 10),
                          protocol.Refused("bad rate"), protocol.Ack("RATE"),
                          protocol.Refused("unknown command"), protocol.Ack("GO")]
    samples = [e for e in events if isinstance(e, protocol.GasSample)]
    assert len(samples) == 10  # 20 Hz for 0.5 s
