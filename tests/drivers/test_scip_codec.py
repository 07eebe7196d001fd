"""SCIP 2.0 codec: checksums, encodings, status codes, replies, echo matching, real URG logs."""

import os
from pathlib import Path

import numpy as np
import pytest

from drivers.urg import scip
from swarmd.errors import ConfigError, RemoteProtocolError

def _fixtures_dir() -> Path:
    """The shared fixtures: $SWARMD_SHARED_DIR when set, else ../shared beside the clone (as CI
    lays it out). Never a machine's own path: a clone made elsewhere sets the variable."""
    named = os.environ.get("SWARMD_SHARED_DIR")
    root = Path(named) if named else Path(__file__).resolve().parents[2].parent / "shared"
    if not (root / "fixtures").is_dir():
        how = "$SWARMD_SHARED_DIR" if named else "../shared beside the clone"
        # fails the test that needs them (the rest of the suite still runs), naming what is missing
        pytest.fail(f"shared fixtures not found: {root / 'fixtures'} ({how}) is not a directory; "
                    f"clone the shared fixtures beside this repository or set SWARMD_SHARED_DIR")
    return root / "fixtures"


def _breezyslam(name: str) -> Path:
    return _fixtures_dir() / "breezyslam" / name


GD_FIXTURE_NAME = "exp1_scan0_GD.scip"


def load_log(name):
    rows = [line.split() for line in _breezyslam(name).read_text().splitlines()]
    return np.array([[int(t) for t in r[:1]] + [int(t) for t in r[24:706]] for r in rows], dtype=np.int64)


# ----------------------------------------------------------------- checksums and encodings

@pytest.mark.parametrize("payload,expected", [(b"00", "P"), (b"99", "b"), (b"0E", "e")])
def test_status_checksums(payload, expected):
    assert chr(scip.checksum(payload)) == expected


@pytest.mark.parametrize("chars,value", [("CB", 1234), ("1Dh", 5432), ("m2@0", 16_000_000)])
def test_spec_encodings(chars, value):
    assert scip.decode_value(chars) == value
    assert scip.encode_value(value, len(chars)) == chars.encode()


def test_vectorised_encoding_round_trip():
    values = np.array([0, 1, 19, 20, 4095, 5600, 262143])
    assert list(scip.decode_values(scip.encode_values(values, 3), 3)) == list(values)
    assert list(scip.decode_values(b"CB", 2)) == [1234]
    with pytest.raises(ConfigError):
        scip.encode_values([4096], 2)


def test_info_line_checksum_leaves_out_semicolon():
    # checked by hand: sum("DMIN:20") = 68+77+73+78+58+50+48 = 452; 452 & 63 = 4; 4 + 48 = '4'
    reply = scip.encode_info_reply("PP", {"DMIN": "20"})
    assert b"DMIN:20;4\n" in reply


# ----------------------------------------------------------------- commands

def test_command_lines():
    assert scip.scip2() == b"SCIP2.0\n"
    assert scip.vv() == b"VV\n"
    assert scip.pp("a1") == b"PP;a1\n"
    assert scip.ii() == b"II\n" and scip.bm() == b"BM\n" and scip.qt() == b"QT\n" and scip.rs() == b"RS\n"
    assert scip.gd(44, 725, 1) == b"GD0044072501\n"
    assert scip.gs(0, 768, 3, tag="x") == b"GS0000076803;x\n"
    assert scip.md(44, 725, 1, 0, 0) == b"MD0044072501000\n"
    assert scip.ms(44, 725, 2, 1, 5, tag="s.1") == b"MS0044072502105;s.1\n"


@pytest.mark.parametrize("call,field", [
    (lambda: scip.gd(100, 50), "end_step"),
    (lambda: scip.gd(-1, 50), "start_step"),
    (lambda: scip.gd(0, 10, 100), "cluster"),
    (lambda: scip.md(0, 10, 1, 10, 0), "scan_interval"),
    (lambda: scip.md(0, 10, 1, 0, 100), "scan_count"),
    (lambda: scip.vv(tag="bad;tag"), "tag"),
    (lambda: scip.vv(tag="x" * 17), "tag"),
])
def test_bad_command_arguments(call, field):
    with pytest.raises(ConfigError) as err:
        call()
    assert err.value.field == field


# ----------------------------------------------------------------- replies

def test_gd_fixture_decodes_to_log_tokens():
    data = _breezyslam(GD_FIXTURE_NAME).read_bytes()
    assert len(data) == 2134
    (reply,) = scip.ScipParser().feed(data)
    assert isinstance(reply, scip.ScanReply) and reply.ok
    first = _breezyslam("exp1.dat").read_text().splitlines()[0].split()
    expected = np.array([int(t) for t in first[24:706]])
    assert np.array_equal(reply.raw, expected)
    r = reply.ranges_m()
    assert np.all(np.isinf(r[expected < 20]))
    assert np.allclose(r[expected >= 20], expected[expected >= 20] / 1000.0)
    assert reply.timestamp_ms == (int(first[0]) // 1000) & 0xFFFFFF
    # our encoder makes the very same bytes
    assert scip.encode_data_reply("GD0044072501", expected, reply.timestamp_ms) == data


def test_gd_fixture_partial_reads_at_every_byte():
    data = _breezyslam(GD_FIXTURE_NAME).read_bytes()
    ref = scip.ScipParser().feed(data)[0].raw
    for cut in range(len(data) + 1):
        parser = scip.ScipParser()
        events = parser.feed(data[:cut]) + parser.feed(data[cut:])
        assert len(events) == 1 and np.array_equal(events[0].raw, ref), cut


def test_every_logged_scan_round_trips():
    for name in ("exp1.dat", "exp2.dat"):
        log = load_log(name)
        stream = b"".join(
            scip.encode_data_reply(f"MD0044072501{0:02d};t", row[1:], int(row[0] // 1000), status="99")
            for row in log)
        events = scip.ScipParser().feed(stream)
        assert len(events) == len(log)
        assert all(isinstance(e, scip.ScanReply) for e in events)
        got = np.stack([e.raw for e in events])
        assert np.array_equal(got, log[:, 1:])
        stamps = np.array([e.timestamp_ms for e in events])
        assert np.array_equal(stamps, (log[:, 0] // 1000) & 0xFFFFFF)


def test_value_straddling_a_line_break():
    values = np.arange(30) * 100 + 20  # 90 characters: the 22nd value spans lines 1 and 2
    reply = scip.encode_data_reply("GD0000002901", values, 5)
    lines = reply.split(b"\n")
    assert len(lines[3]) == 65  # 64 data characters + sum
    (ev,) = scip.ScipParser().feed(reply)
    assert list(ev.raw) == list(values)


def test_two_char_gs_reply():
    values = [20, 4095, 1234]
    (ev,) = scip.ScipParser().feed(scip.encode_data_reply("GS0000000201", values, 0, chars=2))
    assert list(ev.raw) == values


def test_data_checksum_error_is_a_corrupt_reply_and_parser_recovers():
    good = _breezyslam(GD_FIXTURE_NAME).read_bytes()
    bad = bytearray(good)
    bad[200] = ord("1") if bad[200] != ord("1") else ord("2")
    parser = scip.ScipParser()
    events = parser.feed(bytes(bad) + good)
    assert isinstance(events[0], scip.CorruptReply) and "data line" in events[0].reason
    assert isinstance(events[1], scip.ScanReply)
    assert parser.corrupt_replies == 1


def test_wrong_value_count_is_corrupt():
    reply = scip.encode_data_reply("GD0000000901", [100] * 9, 0)  # asks for 10 values
    (ev,) = scip.ScipParser().feed(reply)
    assert isinstance(ev, scip.CorruptReply) and "expected 10" in ev.reason


def test_overlong_line_is_reported_once_and_skipped():
    parser = scip.ScipParser(max_line=70)
    noise = b"GD0044072501\n00P\n" + b"0" * 500 + b"\n" + b"more\n\n"
    events = parser.feed(noise[:100]) + parser.feed(noise[100:])
    assert len(events) == 1 and isinstance(events[0], scip.CorruptReply)
    (ev,) = parser.feed(_breezyslam(GD_FIXTURE_NAME).read_bytes())
    assert isinstance(ev, scip.ScanReply)


def test_info_reply_and_lenient_serial_line():
    pp = scip.encode_info_reply("PP", {"MODL": "URG-04LX(Hokuyo Automatic Co.,Ltd.)", "DMIN": "20",
                                        "DMAX": "5600", "ARES": "1024", "AMIN": "44", "AMAX": "725",
                                        "AFRT": "384", "SCAN": "600"})
    (ev,) = scip.ScipParser().feed(pp)
    assert isinstance(ev, scip.InfoReply) and ev.info["ARES"] == "1024" and ev.info["SCAN"] == "600"
    # a serial line whose sum includes the semicolon (seen on URG-04LX firmware) is accepted
    payload = b"SERI:H0812345;"
    vv = b"VV\n00P\nSERI:H0812345;" + bytes([scip.checksum(payload)]) + b"\n\n"
    (ev,) = scip.ScipParser().feed(vv)
    assert isinstance(ev, scip.InfoReply) and ev.info["SERI"] == "H0812345"
    # ...but not on other lines
    bad = b"VV\n00P\nFIRM:3.4.03;" + bytes([scip.checksum(b"FIRM:3.4.03;")]) + b"\n\n"
    (ev,) = scip.ScipParser().feed(bad)
    assert isinstance(ev, scip.CorruptReply)


@pytest.mark.parametrize("command,status,name", [
    ("GD0044072501", "10", "laser_off"),
    ("GD0044072501", "04", "end_step_out_of_range"),
    ("MD0044072501000", "06", "bad_scan_interval"),
    ("MD0044072501000", "07", "bad_scan_count"),
    ("MD0044072501000", "55", "hardware_fault"),
    ("BM", "01", "laser_fault"),
    ("XX", "0D", "undefined_command"),
    ("GD0044072501", "0B", "buffer_shortage_or_repeated"),
])
def test_error_statuses_become_named_errors(command, status, name):
    (ev,) = scip.ScipParser().feed(scip.encode_status_reply(command, status))
    assert isinstance(ev, scip.StatusReply) and not ev.ok
    with pytest.raises(scip.ScipStatusError) as err:
        scip.check_status(ev)
    assert err.value.name == name and isinstance(err.value, RemoteProtocolError)


@pytest.mark.parametrize("command,status", [("SCIP2.0", "0E"), ("SCIP2.0", "0"), ("BM", "02"),
                                            ("BM", "00"), ("QT", "00")])
def test_success_statuses(command, status):
    (ev,) = scip.ScipParser().feed(scip.encode_status_reply(command, status))
    assert ev.ok
    scip.check_status(ev)


def test_bad_status_checksum_is_corrupt():
    (ev,) = scip.ScipParser().feed(b"QT\n00Q\n\n")
    assert isinstance(ev, scip.CorruptReply)


# ----------------------------------------------------------------- echo matching and streams

def test_md_stream_with_remaining_counter():
    conn = scip.ScipConnection()
    line = conn.send(scip.md(44, 725, 1, 0, 3, tag="r1"))
    cmd = scip.parse_command(line)
    assert (cmd.code, cmd.params, cmd.tag) == ("MD", "0044072501003", "r1")
    data = scip.encode_status_reply(cmd.raw, "00")
    values = np.full(682, 1000)
    for remaining in (2, 1, 0):
        data += scip.encode_data_reply(scip.md_echo(cmd, remaining), values, 100 * remaining, status="99")
    events = conn.receive(data)
    assert isinstance(events[0], scip.StatusReply) and events[0].status == "00"
    scans = events[1:]
    assert [e.remaining for e in scans] == [2, 1, 0]
    assert all(isinstance(e, scip.ScanReply) for e in scans)
    assert conn.stream is None  # the last scan ended the stream
    # a further scan of the finished stream is stale
    (late,) = conn.receive(scip.encode_data_reply(scip.md_echo(cmd, 0), values, 0, status="99"))
    assert isinstance(late, scip.StaleReply)


def test_md_stream_forever_keeps_running_until_qt():
    conn = scip.ScipConnection()
    cmd = scip.parse_command(conn.send(scip.md(44, 725, 1, 0, 0)))
    data = scip.encode_status_reply(cmd.raw, "00")
    values = np.full(682, 1500)
    # an endless stream echoes remaining 00 on every scan
    data += b"".join(scip.encode_data_reply(scip.md_echo(cmd, 0), values, t, status="99") for t in range(5))
    events = conn.receive(data)
    assert all(isinstance(e, scip.ScanReply) for e in events[1:]) and len(events) == 6
    assert conn.stream is not None
    conn.send(scip.qt())
    (qt,) = conn.receive(scip.encode_status_reply("QT", "00"))
    assert qt.ok and conn.stream is None


def test_late_reply_for_another_tag_is_not_taken():
    conn = scip.ScipConnection()
    conn.send(scip.gd(44, 725, 1, tag="b"))
    old = scip.encode_data_reply("GD0044072501;a", np.full(682, 500), 1)
    new = scip.encode_data_reply("GD0044072501;b", np.full(682, 700), 2)
    events = conn.receive(old + new)
    assert isinstance(events[0], scip.StaleReply)
    assert isinstance(events[1], scip.ScanReply) and events[1].raw[0] == 700
    assert conn.pending is None


def test_step_angles_and_clusters():
    a = scip.step_angles(44, 725)
    assert len(a) == 682
    assert np.degrees(a[0]) == pytest.approx(-119.53, abs=0.01)
    assert np.degrees(a[-1]) == pytest.approx(119.88, abs=0.01)
    assert scip.step_angles(384, 384)[0] == 0.0
    a3 = scip.step_angles(383, 388, cluster=3)  # groups 383-385 and 386-388
    assert np.allclose(a3, (np.array([384, 387]) - 384) * 2 * np.pi / 1024)
