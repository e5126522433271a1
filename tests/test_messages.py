"""The s message on the wire, and every way a received one is dropped before a controller sees it."""

from __future__ import annotations

import math

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.messages import MAX_S_BYTES, Drop, SMessage, decode_s
from agent.node import RobotNode
from sim.scenario import load_scenario

PAPER = "scenarios/paper.toml"


def pack(obj) -> bytes:
    return msgpack.packb(obj)


GOOD = {"id": "r2", "seq": 7, "s": 1.5, "t": 0.25}


@pytest.mark.parametrize("payload, reason", [
    (b"\xc1", Drop.NOT_MSGPACK),  # 0xc1 is never used in msgpack
    (b"\x92\x01", Drop.NOT_MSGPACK),  # truncated array
    (pack(GOOD) + b"\x00", Drop.NOT_MSGPACK),  # trailing bytes
    (pack([1, 2, 3]), Drop.NOT_MAP),
    (pack(3.5), Drop.NOT_MAP),
    (pack({"id": "r2", "seq": 7, "s": 1.5}), Drop.MISSING_FIELD),
    (pack({**GOOD, "v": 2.0}), Drop.EXTRA_FIELD),
    (pack({**GOOD, "seq": 7.0}), Drop.WRONG_TYPE),
    (pack({**GOOD, "seq": True}), Drop.WRONG_TYPE),
    (pack({**GOOD, "s": "1.5"}), Drop.WRONG_TYPE),
    (pack({**GOOD, "t": None}), Drop.WRONG_TYPE),
    (pack({**GOOD, "id": 2}), Drop.WRONG_TYPE),
    (pack({**GOOD, "s": math.nan}), Drop.NON_FINITE),
    (pack({**GOOD, "s": math.inf}), Drop.NON_FINITE),
    (pack({**GOOD, "t": -math.inf}), Drop.NON_FINITE),
    (pack({**GOOD, "id": "r3"}), Drop.SENDER_MISMATCH),
    (b"\x00" * (MAX_S_BYTES + 1), Drop.OVERSIZED),
])
def test_decoder_drop_reasons(payload, reason):
    assert decode_s(payload, "r2") is reason


def test_decoder_round_trip():
    msg = SMessage("r2", 7, 1.5, 0.25)
    assert decode_s(msg.encode(), "r2") == msg
    assert set(msgpack.unpackb(msg.encode())) == {"id", "seq", "s", "t"}
    assert len(msg.encode()) <= MAX_S_BYTES


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2 * MAX_S_BYTES))
def test_decoder_never_raises_on_bytes(payload):
    out = decode_s(payload, "r2")
    assert isinstance(out, (SMessage, Drop))


msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats() | st.text(max_size=8) | st.binary(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=4), children, max_size=5),
    max_leaves=10)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(["id", "seq", "s", "t", "x"]), msgpack_values, max_size=5))
def test_decoder_accepts_only_well_formed_maps(obj):
    out = decode_s(msgpack.packb(obj), "r2")
    if isinstance(out, SMessage):
        assert set(obj) == {"id", "seq", "s", "t"} and obj["id"] == "r2"
        assert math.isfinite(out.s) and math.isfinite(out.t) and isinstance(out.seq, int)


def node() -> RobotNode:
    return RobotNode(load_scenario(PAPER), "r1", lambda b: None, lambda b: None)


def test_node_drops_replays_jumps_and_strangers_and_counts_them():
    n = node()
    assert n.receive("r2", SMessage("r2", 10, 0.5, 0.1).encode(), 0.1) is None
    assert n.receive("r2", SMessage("r2", 10, 0.6, 0.1).encode(), 0.2) is Drop.REPLAY
    assert n.receive("r2", SMessage("r2", 9, 0.6, 0.1).encode(), 0.2) is Drop.REPLAY
    # 0.1 s later s may have moved at most 4 vmax * 0.1 + 1 = 3.4 m
    assert n.receive("r2", SMessage("r2", 11, 0.5 + 3.5, 0.2).encode(), 0.2) is Drop.JUMP
    assert n.receive("r2", SMessage("r2", 11, 0.5 + 3.3, 0.2).encode(), 0.2) is None
    assert n.receive("r2", SMessage("r2", 12, 1e300, 0.3).encode(), 0.3) is Drop.JUMP
    assert n.receive("r3", SMessage("r3", 1, 0.0, 0.0).encode(), 0.3) is Drop.NOT_NEIGHBOUR
    assert n.receive("r2", b"garbage", 0.3) is Drop.NOT_MSGPACK
    assert dict(n.count.drops) == {"replay": 2, "jump": 2, "not_neighbour": 1, "not_msgpack": 1}
    assert dict(n.count.rx) == {"r2": 2}
    # only the accepted values reach the coordination law
    assert n.neighbour_information(0.3) == (1, pytest.approx((0.5 + 3.3) / 10.0))


def test_first_message_is_checked_against_the_scenario_start():
    n = node()
    # r4 starts at s0 = 0: at t = 1 s it cannot be 100 m along
    assert n.receive("r4", SMessage("r4", 100, 100.0, 1.0).encode(), 1.0) is Drop.JUMP
    assert n.receive("r4", SMessage("r4", 100, 20.0, 1.0).encode(), 1.0) is None
