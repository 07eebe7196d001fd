"""Roomba / Create 2 Open Interface codec: byte-exact encodings, packet decoding, stream resync."""

import math
import random

import pytest

from drivers.roomba import oi
from drivers.roomba.packets import (
    GROUPS, PACKETS, PacketLengthError, decode_packet, decode_reply, encode_packet,
    encode_reply,
)
from drivers.roomba.stream import (
    ReplyReader, StreamParser, checksum, encode_frame, split_banner,
)
from swarmd.errors import ConfigError


# ----------------------------------------------------------------- spec worked examples

def test_drive_spec_example():
    assert list(oi.drive(-200, 500)) == [137, 255, 56, 1, 244]


def test_query_list_spec_example():
    assert list(oi.query_list([7, 13])) == [149, 2, 7, 13]


def test_stream_request_spec_example():
    assert list(oi.stream([29, 13])) == [148, 2, 29, 13]


def test_stream_frame_spec_example():
    frame = bytes([19, 5, 29, 2, 25, 13, 0, 163])
    assert sum(frame) == 256
    parser = StreamParser([29, 13])
    (got,) = parser.feed(frame)
    assert got.values["cliff_front_left_signal"] == 537
    assert got.values["virtual_wall"] == 0
    assert encode_frame([29, 13], got.values) == frame


# ----------------------------------------------------------------- command encoders

def test_simple_opcodes():
    assert oi.start() == b"\x80"
    assert oi.safe() == bytes([131])
    assert oi.full() == bytes([132])
    assert oi.power() == bytes([133])
    assert oi.reset() == bytes([7])
    assert oi.stop() == bytes([173])
    assert oi.pause_resume_stream(False) == bytes([150, 0])
    assert oi.pause_resume_stream(True) == bytes([150, 1])
    assert oi.sensors(100) == bytes([142, 100])


@pytest.mark.parametrize("rate,code", [(115200, 11), (57600, 10), (19200, 7), (300, 0)])
def test_baud(rate, code):
    assert oi.baud(rate) == bytes([129, code])


def test_drive_special_radii():
    assert list(oi.drive(100, oi.RADIUS_STRAIGHT)) == [137, 0, 100, 0x80, 0x00]
    assert list(oi.drive(100, 32767)) == [137, 0, 100, 0x7F, 0xFF]
    assert list(oi.drive(100, oi.RADIUS_SPIN_CW)) == [137, 0, 100, 0xFF, 0xFF]
    assert list(oi.drive(100, oi.RADIUS_SPIN_CCW)) == [137, 0, 100, 0x00, 0x01]


def test_drive_direct_right_wheel_first():
    assert list(oi.drive_direct(300, -100)) == [145, 0x01, 0x2C, 0xFF, 0x9C]


@pytest.mark.parametrize("call,field", [
    (lambda: oi.drive(501, 0), "velocity_mm_s"),
    (lambda: oi.drive(0, 2001), "radius_mm"),
    (lambda: oi.drive_direct(-501, 0), "right_mm_s"),
    (lambda: oi.drive_direct(0, 600), "left_mm_s"),
    (lambda: oi.baud(12345), "baud"),
    (lambda: oi.stream([]), "stream_ids"),
    (lambda: oi.query_list([7, 99]), "query_ids"),
    (lambda: oi.drive_direct(1.5, 0), "right_mm_s"),
])
def test_bad_arguments_name_the_field(call, field):
    with pytest.raises(ConfigError) as err:
        call()
    assert err.value.field == field
    assert field in str(err.value)


def test_command_decoder_splits_any_read_boundary():
    stream_bytes = (oi.start() + oi.safe() + oi.stream([7, 43, 44]) + oi.drive_direct(100, -50)
                    + oi.query_list([7, 13]) + oi.baud(57600) + oi.stop())
    for cut in range(len(stream_bytes) + 1):
        dec = oi.CommandDecoder()
        cmds = dec.feed(stream_bytes[:cut]) + dec.feed(stream_bytes[cut:])
        assert [c.op for c in cmds] == [128, 131, 148, 145, 149, 129, 173]
        dd = cmds[3]
        assert (dd.s16(0), dd.s16(1)) == (100, -50)
        assert cmds[2].ids == (7, 43, 44)


# ----------------------------------------------------------------- packet decoding

def test_group_sizes_match_spec_table():
    expected = {0: 26, 1: 10, 2: 6, 3: 10, 4: 14, 5: 12, 6: 52, 100: 80, 101: 28, 106: 12, 107: 9}
    assert {g: PACKETS[g] for g in GROUPS} == expected


SINGLE_CASES = [
    (7, bytes([0b1011]), {"bump_right": True, "bump_left": True, "wheel_drop_right": False,
                          "wheel_drop_left": True}),
    (8, b"\x01", {"wall": 1}),
    (9, b"\x01", {"cliff_left": 1}),
    (10, b"\x00", {"cliff_front_left": 0}),
    (11, b"\x01", {"cliff_front_right": 1}),
    (12, b"\x01", {"cliff_right": 1}),
    (19, bytes([0xFF, 0x38]), {"distance_m": -0.2}),
    (20, bytes([0x00, 0x5A]), {"angle_rad": math.pi / 2}),
    (21, b"\x02", {"charging_state": 2}),
    (22, bytes([0x3A, 0x98]), {"voltage_v": 15.0}),
    (23, bytes([0xFC, 0x18]), {"current_a": -1.0}),
    (24, bytes([0xFB]), {"temperature_c": -5}),
    (25, bytes([0x0A, 0x8C]), {"charge_mah": 2700}),
    (26, bytes([0x0B, 0xB8]), {"capacity_mah": 3000}),
    (34, b"\x02", {"charger_internal": False, "charger_home_base": True}),
    (35, b"\x02", {"oi_mode": 2}),
    (39, bytes([0xFE, 0x0C]), {"requested_velocity_m_s": -0.5}),
    (40, bytes([0x07, 0xD0]), {"requested_radius_m": 2.0}),
    (41, bytes([0x00, 0x64]), {"requested_right_velocity_m_s": 0.1}),
    (42, bytes([0xFF, 0x9C]), {"requested_left_velocity_m_s": -0.1}),
    (43, bytes([0x80, 0x00]), {"left_encoder_counts": -32768}),
    (44, bytes([0x7F, 0xFF]), {"right_encoder_counts": 32767}),
    (45, bytes([0b100101]), {"light_bumper_left": True, "light_bumper_front_left": False,
                             "light_bumper_center_left": True, "light_bumper_center_right": False,
                             "light_bumper_front_right": False, "light_bumper_right": True}),
    (46, bytes([0x0F, 0xFF]), {"light_bump_left_signal": 4095}),
    (47, bytes([0x00, 0x01]), {"light_bump_front_left_signal": 1}),
    (48, bytes([0x01, 0x00]), {"light_bump_center_left_signal": 256}),
    (49, bytes([0x00, 0x10]), {"light_bump_center_right_signal": 16}),
    (50, bytes([0x02, 0x00]), {"light_bump_front_right_signal": 512}),
    (51, bytes([0x00, 0x00]), {"light_bump_right_signal": 0}),
    (54, bytes([0x01, 0xF4]), {"left_motor_current_a": 0.5}),
    (55, bytes([0xFE, 0x0C]), {"right_motor_current_a": -0.5}),
    (56, bytes([0x00, 0x0A]), {"main_brush_current_a": 0.01}),
    (57, bytes([0x03, 0xE8]), {"side_brush_current_a": 1.0}),
    (58, b"\x03", {"stasis_toggling": True, "stasis_disabled": True}),
]


@pytest.mark.parametrize("pid,data,expected", SINGLE_CASES)
def test_single_packet_decoding(pid, data, expected):
    got = decode_packet(pid, data)
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        assert got[key] == pytest.approx(value), key
    assert encode_packet(pid, got) == data


def test_every_supported_packet_round_trips_random_bytes():
    rng = random.Random(7)
    for pid, size in PACKETS.items():
        for _ in range(20):
            data = bytes(rng.randrange(256) for _ in range(size))
            values = decode_packet(pid, data)
            again = encode_packet(pid, values)
            # unused bits of bit-field packets are not kept; everything else is exact
            assert decode_packet(pid, again) == values, pid


def test_group_100_offsets():
    data = bytearray(80)
    data[0] = 0b0001          # packet 7 bump right
    data[12:14] = (-123).to_bytes(2, "big", signed=True)  # distance
    data[14:16] = (45).to_bytes(2, "big", signed=True)    # angle
    data[40] = 3              # OI mode
    data[52:54] = (1000).to_bytes(2, "big")
    data[54:56] = (65535).to_bytes(2, "big")
    data[56] = 0b100000       # light bumper right
    data[79] = 0b01           # stasis toggling
    v = decode_packet(100, bytes(data))
    assert v["bump_right"] and not v["bump_left"]
    assert v["distance_m"] == pytest.approx(-0.123)
    assert v["angle_rad"] == pytest.approx(math.radians(45))
    assert v["oi_mode"] == 3
    assert v["left_encoder_counts"] == 1000 and v["right_encoder_counts"] == -1
    assert v["light_bumper_right"] and v["stasis_toggling"]


def test_groups_are_concatenations_of_members():
    rng = random.Random(3)
    for gid, members in GROUPS.items():
        parts = [bytes(rng.randrange(256) for _ in range(PACKETS[m])) for m in members]
        merged = {}
        for m, part in zip(members, parts):
            merged.update(decode_packet(m, part))
        assert decode_packet(gid, b"".join(parts)) == merged


def test_wrong_length_is_a_peer_error():
    with pytest.raises(PacketLengthError):
        decode_packet(22, b"\x01")
    with pytest.raises(PacketLengthError):
        decode_reply([7, 13], b"\x00")


def test_query_list_reply_by_expected_length():
    values = {"bump_left": True, "virtual_wall": 1, "voltage_v": 14.4}
    data = encode_reply([7, 13, 22], values)
    assert len(data) == 4
    reader = ReplyReader([7, 13, 22])
    assert reader.feed(data[:2]) == (None, b"")
    got, rest = reader.feed(data[2:] + b"\x99")
    assert got["bump_left"] and got["virtual_wall"] == 1 and got["voltage_v"] == pytest.approx(14.4)
    assert rest == b"\x99"


def test_reset_banner_is_skipped():
    banner = b"bl-start\r\nSTR730\r\n2007-05-14-1715-L   \r\nr3_robot/tags/release-3.3.0\r\n"
    reply = encode_reply([7, 35], {"bump_left": True, "oi_mode": 1})
    lines, rest = split_banner(banner + reply)
    assert lines[-1] == "r3_robot/tags/release-3.3.0" and len(lines) == 4
    assert rest == reply


# ----------------------------------------------------------------- stream frames

IDS = [7, 9, 10, 11, 12, 35, 43, 44, 22]


def _frame(i):
    return encode_frame(IDS, {"bump_left": i % 2 == 1, "cliff_right": 0, "oi_mode": 2,
                              "left_encoder_counts": 19 * i, "right_encoder_counts": 19 + i,
                              "voltage_v": 14.0 + i / 1000})


def test_checksum_helper():
    assert checksum(bytes([19, 5, 29, 2, 25, 13, 0])) == 163


def test_concatenated_frames():
    data = b"".join(_frame(i) for i in range(10))
    parser = StreamParser(IDS)
    frames = parser.feed(data)
    assert [f.values["left_encoder_counts"] for f in frames] == [19 * i for i in range(10)]
    assert parser.corrupt_frames == 0 and parser.skipped_bytes == 0


def test_partial_reads_split_at_every_byte():
    data = _frame(1) + _frame(2)
    for cut in range(len(data) + 1):
        parser = StreamParser(IDS)
        frames = parser.feed(data[:cut]) + parser.feed(data[cut:])
        assert [f.values["left_encoder_counts"] for f in frames] == [19, 38], cut


def test_byte_by_byte():
    parser = StreamParser(IDS)
    frames = []
    for b in _frame(3) + _frame(4):
        frames += parser.feed(bytes([b]))
    assert len(frames) == 2


def test_resync_after_corruption_keeps_following_frames():
    good = [_frame(i) for i in range(6)]
    bad = bytearray(good[2])
    bad[5] ^= 0x40  # corrupt a data byte: checksum fails
    data = good[0] + good[1] + bytes(bad) + good[3] + b"\x13\x13garbage\x13" + good[4] + good[5][:7]
    parser = StreamParser(IDS)
    frames = parser.feed(data)
    assert [f.values["left_encoder_counts"] for f in frames] == [0, 19, 57, 76]
    assert parser.corrupt_frames >= 1
    frames = parser.feed(good[5][7:])
    assert [f.values["left_encoder_counts"] for f in frames] == [95]


def test_header_byte_inside_data_does_not_lose_frames():
    # encoder value 19 * 257 puts 19 in both data bytes; a truncated frame precedes a good one
    f = encode_frame(IDS, {"left_encoder_counts": 19 * 257, "right_encoder_counts": 19})
    data = f[:9] + f + f
    parser = StreamParser(IDS)
    frames = parser.feed(data)
    assert len(frames) == 2
    assert frames[0].values["left_encoder_counts"] == 19 * 257


def test_wrong_ids_are_rejected():
    other = encode_frame([7, 9, 10, 11, 12, 35, 43, 44, 23], {})  # same length, different last id
    parser = StreamParser(IDS)
    assert parser.feed(other) == []
    assert parser.corrupt_frames == 1


def test_random_noise_between_frames():
    rng = random.Random(11)
    data = bytearray()
    for i in range(50):
        data += bytes(rng.randrange(256) for _ in range(rng.randrange(0, 12)))
        data += _frame(i)
    parser = StreamParser(IDS)
    got = [f.values["left_encoder_counts"] for f in parser.feed(bytes(data))]
    # noise may rarely form a valid-looking frame; every real frame must be found, in order
    real = [19 * i for i in range(50)]
    it = iter(got)
    assert all(any(x == r for x in it) for r in real)
