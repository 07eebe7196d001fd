"""Wire messages: every malformed input is a BadMessage with a cause, never another exception."""

import math
import random

import msgpack
import pytest

from swarmd.messages import BadMessage, DropCounter, SCHEMA_VERSION, pack, receive, unpack

GOOD_STATE = {"robot": "r01", "seq": 3, "tick": 7, "t": 0.7, "pose": [1.0, 2.0, 0.5], "wind": [5.0, 0.0],
              "gas": 0.0, "detection": False}


def test_state_round_trip():
    d = unpack("state", pack("state", GOOD_STATE))
    assert d == GOOD_STATE


def test_hardware_state_without_tick_gets_minus_one():
    body = dict(GOOD_STATE)
    del body["tick"]
    assert unpack("state", pack("state", body))["tick"] == -1


@pytest.mark.parametrize(
    "payload, cause",
    [
        (b"\xc1\xc1\xc1", "not_msgpack"),
        (msgpack.packb([1, 2, 3]), "not_a_map"),
        (msgpack.packb({**GOOD_STATE, "v": 0}), "bad_version"),
        (msgpack.packb({**GOOD_STATE}), "bad_version"),  # no version at all
        (msgpack.packb({**GOOD_STATE, "v": SCHEMA_VERSION, "pose": [1.0, math.nan, 0.0]}), "non_finite"),
        (msgpack.packb({**GOOD_STATE, "v": SCHEMA_VERSION, "gas": math.inf}), "non_finite"),
        (msgpack.packb({**GOOD_STATE, "v": SCHEMA_VERSION, "pose": [1.0, 2.0]}), "bad_field"),
        (msgpack.packb({**GOOD_STATE, "v": SCHEMA_VERSION, "robot": "a/b"}), "bad_field"),
        (msgpack.packb({**GOOD_STATE, "v": SCHEMA_VERSION, "detection": 1}), "bad_field"),
        (msgpack.packb({**GOOD_STATE, "v": SCHEMA_VERSION, "seq": "3"}), "bad_field"),
        (msgpack.packb({"v": SCHEMA_VERSION, "robot": "r01"}), "missing_field"),
        (b"\x80" + b"x" * 9000, "too_large"),
    ],
)
def test_bad_state_causes(payload, cause):
    with pytest.raises(BadMessage) as e:
        unpack("state", payload)
    assert e.value.cause == cause


def test_receive_counts_by_cause():
    drops = DropCounter()
    assert receive("state", b"garbage\xc1", drops) is None
    assert receive("state", msgpack.packb({"v": 99}), drops) is None
    assert receive("state", pack("state", GOOD_STATE), drops) is not None
    assert drops.snapshot() == {"state:bad_version": 1, "state:not_msgpack": 1}


def test_random_bytes_never_escape_as_other_exceptions():
    rng = random.Random(4)
    drops = DropCounter()
    for i in range(3000):
        n = rng.randrange(0, 300)
        blob = bytes(rng.randrange(256) for _ in range(n))
        for kind in ("state", "event", "control", "status", "wind", "pose_fix"):
            receive(kind, blob, drops)
    assert drops.total == 3000 * 6


def test_control_params_must_be_scalars():
    good = pack("control", {"cmd": "params", "params": {"d1_m": 0.5, "formation": "line"}})
    assert unpack("control", good)["params"] == {"d1_m": 0.5, "formation": "line"}
    bad = msgpack.packb({"v": 1, "cmd": "params", "params": {"d1_m": [1, 2]}})
    with pytest.raises(BadMessage):
        unpack("control", bad)
    with pytest.raises(BadMessage):
        unpack("control", msgpack.packb({"v": 1, "cmd": "self-destruct"}))


def test_pack_refuses_what_it_would_refuse_to_receive():
    with pytest.raises(BadMessage):
        pack("state", {**GOOD_STATE, "pose": [math.nan, 0, 0]})
