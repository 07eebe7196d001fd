"""Gas ADC bridge: line protocol, conversions, detection with hysteresis, calibration, over a pty."""

import json
import os

import numpy as np
import pytest

from swarmd.driver import DriverFault
from drivers_wait import wait_for
from drivers.gas import calibration, protocol, sensors
from drivers.gas.bridge import Channel, GasBridge
from drivers.gas.detector import GasDetector
from sim.emulators.gas import EmulatedChannel, GasBridgeEmulator
from swarmd.errors import ConfigError


# ----------------------------------------------------------------- protocol

def test_checksum_is_xor_between_dollar_and_star():
    # 'OK,ID': 0x4F^0x4B = 0x04, ^0x2C = 0x28, ^0x49 = 0x61, ^0x44 = 0x25.
    assert protocol.encode_ok("ID") == b"$OK,ID*25\r\n"
    assert protocol.nmea_checksum(b"OK,ID") == 0x25


def test_sample_line_round_trip_and_voltage():
    line = protocol.encode_sample(7, 123456, 1023, 5000, [341, 1023, 0])
    assert line.startswith(b"$GAS,7,123456,1023,5000,341,1023,0*")
    (ev,) = protocol.GasLineParser().feed(line)
    assert ev.counts == (341, 1023, 0)
    assert ev.volts == pytest.approx([341 / 1023 * 5.0, 5.0, 0.0])


def test_partial_reads_split_at_every_byte():
    stream = b"".join(protocol.encode_sample(i, i * 100, 1023, 5000, [i, 2 * i]) for i in range(5))
    stream += protocol.encode_id("gas_bridge", "1.0", 2, 10)
    for cut in range(len(stream) + 1):
        p = protocol.GasLineParser()
        evs = p.feed(stream[:cut]) + p.feed(stream[cut:])
        assert len(evs) == 6 and p.bad_lines == 0
        assert [e.seq for e in evs[:5]] == list(range(5))
        assert evs[5] == protocol.BridgeId("gas_bridge", "1.0", 2, 10)


@pytest.mark.parametrize("bad", [
    b"$GAS,1,2,1023,5000,10*00\r\n",  # wrong checksum
    b"GAS,1,2,1023,5000,10*2C\r\n",  # no $
    b"$GAS,1,2,1023,5000\r\n",  # no checksum
    protocol.frame("GAS,1,2,1023,5000"),  # no channels
    protocol.frame("GAS,1,2,1023,5000,2000"),  # count above full scale
    protocol.frame("GAS,x,2,1023,5000,10"),  # not a number
    protocol.frame("WHAT,1"),  # unknown kind
    b"$" + b"9" * 400 + b"\r\n",  # over-long line
])
def test_bad_lines_are_counted_and_dropped(bad):
    p = protocol.GasLineParser()
    good = protocol.encode_sample(1, 0, 1023, 5000, [500])
    evs = p.feed(good + bad + good)
    assert len(evs) == 2 and p.bad_lines == 1 and p.last_error


def test_sequence_gaps_count_lost_samples():
    p = protocol.GasLineParser()
    p.feed(b"".join(protocol.encode_sample(s, 0, 1023, 5000, [1]) for s in (65534, 65535, 2)))
    assert p.lost_samples == 2  # 0 and 1 lost across the wrap


def test_rate_command_validates():
    assert protocol.cmd_rate(20) == b"RATE 20\n"
    with pytest.raises(ConfigError, match="driver.gas.rate_hz"):
        protocol.cmd_rate(0)


# ----------------------------------------------------------------- conversions

def test_rs_from_load_voltage():
    # RL 10 k, Vc 5 V, Vout 1 V across RL: Rs = 10k * 4 / 1 = 40 k.
    assert sensors.rs_from_vout(1.0, 10e3, 5.0) == pytest.approx(40e3)
    # Across the sensor instead: Rs = 10k * 1 / 4 = 2.5 k.
    assert sensors.rs_from_vout(1.0, 10e3, 5.0, "sensor") == pytest.approx(2.5e3)
    assert np.isinf(sensors.rs_from_vout(0.0, 10e3, 5.0))


def test_voltage_and_rs_are_inverse():
    rs = np.geomspace(1e3, 2e6, 50)
    for wiring in ("load", "sensor"):
        v = sensors.vout_from_rs(rs, 47e3, 5.0, wiring)
        assert sensors.rs_from_vout(v, 47e3, 5.0, wiring) == pytest.approx(rs)


def test_concentration_curve_round_trip_and_power_law_limit():
    c = np.array([0.0, 1.0, 10.0, 300.0, 5000.0])
    r = sensors.ratio_from_concentration(c, 50.0, 0.51)
    assert r[0] == 1.0 and np.all(np.diff(r) < 0)
    assert sensors.concentration_from_ratio(r, 50.0, 0.51) == pytest.approx(c)
    # At high concentration the curve approaches the datasheet power law: ratio 300->50 ppm about 0.4.
    big = sensors.ratio_from_concentration(np.array([300e3, 50e3]), 1.0, 0.51)
    assert big[0] / big[1] == pytest.approx(6 ** -0.51, rel=1e-3)


def test_tgs2620_power_limit_and_load_check():
    assert sensors.sensor_power_w(450.0, 450.0, 5.0) == pytest.approx(25 / 1800)  # worst case < 15 mW
    with pytest.raises(ConfigError, match=r"ch\.r_load_ohm=100\.0"):
        sensors.check_load(sensors.model("tgs2620"), 100.0, 5.0, "ch")
    with pytest.raises(ConfigError, match="model='tgs9999'"):
        sensors.model("tgs9999")
    assert sensors.model("MiCS-5521").name == "mics5521"


# ----------------------------------------------------------------- detection

def _run(det, rs_values, dt=0.1):
    out = []
    for i, rs in enumerate(rs_values):
        det.update(i * dt, [rs])
        out.append(det.detected)
    return out


def test_detection_needs_confirm_samples_and_clears_with_hysteresis():
    det = GasDetector(1, drop=0.25, confirm=3, tau_s=60.0, r0_ohm=[20e3])
    seq = [20e3] * 5 + [14e3] * 2 + [20e3] + [14e3] * 4 + [16e3] * 3 + [18e3] * 2
    got = _run(det, seq)
    # two low samples then a normal one: no detection; then 3rd consecutive low sample rises.
    assert got[:8] == [False] * 8
    assert got[8:11] == [False, False, True]
    # 16k/20k = 0.8 is below the clearing level 1 - 0.125 = 0.875: stays on; 0.9 clears.
    assert got[12:15] == [True] * 3
    assert got[15] is False


def test_baseline_drifts_slowly_but_not_during_detection():
    det = GasDetector(1, drop=0.25, confirm=1, tau_s=10.0, r0_ohm=[20e3])
    _run(det, [22e3] * 100)  # 10 s of clean air at a higher level: baseline moves most of the way
    assert 21e3 < det.baseline[0] < 22e3
    b = det.baseline[0]
    for i in range(100):
        det.update(10 + i * 0.1, [10e3])
    assert det.detected and det.baseline[0] == b


def test_warmup_skips_readings_then_learns_baseline():
    det = GasDetector(1, warmup_s=1.0)
    for i in range(10):
        assert det.update(i * 0.1, [5e3])[0] == 0.0
    assert np.isnan(det.baseline[0])
    det.update(1.0, [30e3])
    assert det.baseline[0] == 30e3 and not det.detected


def test_detector_rejects_bad_parameters():
    with pytest.raises(ConfigError, match="driver.gas.drop"):
        GasDetector(1, drop=1.5)
    with pytest.raises(ConfigError, match="driver.gas.confirm"):
        GasDetector(1, confirm=0)


# ----------------------------------------------------------------- calibration

def test_clean_air_r0_is_median_and_spread(tmp_path):
    rng = np.random.default_rng(1)
    rs = np.column_stack([20e3 * (1 + 0.01 * rng.standard_normal(200)),
                          300e3 * (1 + 0.2 * rng.standard_normal(200))])
    rs[5, 0] = np.inf  # a dropped reading is ignored
    r0, spread = calibration.clean_air_r0(rs)
    assert r0[0] == pytest.approx(20e3, rel=0.01) and r0[1] == pytest.approx(300e3, rel=0.1)
    assert spread[0] < calibration.MAX_SPREAD < spread[1]
    doc = calibration.build(["a", "b"], ["tgs2620", "mics5521"], r0, spread, 200)
    path = tmp_path / "cal.json"
    calibration.save(path, doc)
    assert calibration.load(path) == {"a": pytest.approx(r0[0]), "b": pytest.approx(r0[1])}
    assert json.loads(path.read_text())["channels"][1]["settled"] is False


def test_calibration_errors_name_the_field(tmp_path):
    with pytest.raises(ConfigError, match="driver.gas.calibration"):
        calibration.load(tmp_path / "missing.json")
    (tmp_path / "x.json").write_text('{"schema": "other"}')
    with pytest.raises(ConfigError, match="not a swarmd.gas-calibration/1"):
        calibration.load(tmp_path / "x.json")
    with pytest.raises(ConfigError, match="calibration.channel"):
        calibration.clean_air_r0(np.array([[1.0, np.inf], [2.0, np.inf]]))
    assert calibration.exponent_from_point(2 ** -0.5, 1.0, 1.0) == pytest.approx(0.5)


# ----------------------------------------------------------------- bridge over a pty

def _wait(pred, timeout=3.0):
    return wait_for(pred, timeout, step=0.02)


def test_bridge_over_pty_detects_the_plume_and_survives_an_unplug():
    emu = GasBridgeEmulator([EmulatedChannel("front", "tgs2620", 10e3, 5.0, 20e3),
                             EmulatedChannel("back", "mics5521", 100e3, 5.0, 300e3)], rate_hz=20)
    bridge = GasBridge(emu.path, [Channel("front", "tgs2620", 10e3, 5.0),
                                  Channel("back", "mics5521", 100e3, 5.0)], confirm=2, rate_hz=20)
    try:
        bridge.open()
        assert bridge.ident.channels == 2 and emu.rate_hz == 20
        r = _wait(bridge.latest)
        # 10-bit quantisation: Rs within 0.5 % of the emulated clean-air values.
        assert r.rs_ohm == pytest.approx([20e3, 300e3], rel=5e-3)
        assert not r.detected and r.gas == pytest.approx(0.0, abs=0.01)
        emu.set_concentration(0.1)
        r = _wait(lambda: (x := bridge.latest()) is not None and x.detected and x)
        assert r.rs_r0[0] == pytest.approx(3 ** -0.51, rel=0.02)
        assert r.gas > 0.5
        emu.set_concentration(0.0)
        _wait(lambda: not bridge.latest().detected)
        emu.unplug()
        _wait(lambda: "serial:gas" in bridge.faults())
        seq_before = bridge.latest().seq
        emu.replug()
        _wait(lambda: bridge.faults() == () and bridge.latest().seq != seq_before)
    finally:
        bridge.close()
        emu.close()


def test_bridge_silent_port_gives_clear_error():
    master, slave = os.openpty()  # a tty with nothing behind it (wrong port, wrong firmware)
    bridge = GasBridge(os.ttyname(slave), [Channel("a")], reply_timeout_s=0.3)
    try:
        with pytest.raises(DriverFault, match="no reply to ID"):
            bridge.open()
    finally:
        bridge.close()
        os.close(master)
        os.close(slave)


def test_missing_port_is_a_named_serial_fault(tmp_path):
    bridge = GasBridge(str(tmp_path / "ttyNONE"), [Channel("a")])
    with pytest.raises(DriverFault, match="no such device") as info:
        bridge.open()
    assert info.value.cause == "serial:gas"
