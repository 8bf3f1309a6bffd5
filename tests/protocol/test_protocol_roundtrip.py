"""Every message and CAN frame round-trips over the whole range of every field."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import CAN_MESSAGES, MESSAGES, Field, decode, decode_can, encode, encode_can
from protocol.framing import HEADER_SIZE, OVERHEAD


def raw_values(fields: tuple[Field, ...]) -> st.SearchStrategy[dict[str, int]]:
    return st.fixed_dictionaries(
        {f.name: st.integers(min_value=f.raw_min, max_value=f.raw_max) for f in fields}
    )


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_serial_raw_round_trip(msg, data):
    raw = data.draw(raw_values(msg.fields))
    seq = data.draw(st.integers(0, 255))
    frame = encode(msg.name, raw, seq=seq, scaled=False)
    assert len(frame) == OVERHEAD + msg.size
    assert frame[4] == msg.type_id and frame[5] == seq and frame[3] == msg.size
    decoded = decode(frame)
    assert decoded.type == msg.name and decoded.seq == seq
    # The decoded SI values encode back to the very same bytes.
    assert encode(msg.name, decoded.fields, seq=seq) == frame
    for f in msg.fields:
        value = decoded.fields[f.name]
        if f.scale is None:
            assert value == raw[f.name]
        else:
            assert value == raw[f.name] * f.scale


@pytest.mark.parametrize("msg", [m for m in CAN_MESSAGES if m.fields], ids=lambda m: m.name)
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_can_raw_round_trip(msg, data):
    raw = data.draw(raw_values(msg.fields))
    base = data.draw(st.integers(0, 0x7F0))
    can_id, payload = encode_can(msg.name, raw, base, scaled=False)
    assert can_id == base + msg.offset and len(payload) == msg.dlc
    decoded = decode_can(can_id, payload, base)
    assert decoded is not None and decoded.type == msg.name
    assert encode_can(msg.name, decoded.fields, base) == (can_id, payload)


def test_serial_fields_sit_at_documented_offsets():
    # The pose layout spelled out by hand, independent of the struct in the catalogue.
    frame = encode(
        "pose",
        {
            "pose_seq": 0x11223344,
            "t_us": 0x55667788,
            "status": 0x0102,
            "x_m": 1e-6 * 0x0A0B0C0D,
            "y_m": -1e-6,
            "heading_rad": math.pi / 2,
        },
        seq=9,
    )
    assert frame[:6] == bytes([0xA5, 0x5A, 1, 22, 0x01, 9])
    assert frame[HEADER_SIZE : HEADER_SIZE + 4] == bytes.fromhex("44332211")
    assert frame[10:14] == bytes.fromhex("88776655")
    assert frame[14:16] == bytes.fromhex("0201")
    assert frame[16:20] == bytes.fromhex("0d0c0b0a")
    assert frame[20:24] == bytes.fromhex("ffffffff")
    assert frame[24:28] == (1 << 30).to_bytes(4, "little")


@given(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6))
def test_heading_wraps_into_minus_pi_pi(angle):
    frame = encode("set_pose", {"x_m": 0.0, "y_m": 0.0, "heading_rad": angle})
    heading = decode(frame).fields["heading_rad"]
    assert -math.pi <= heading < math.pi
    # Same direction as the input angle, to the binary angle's resolution and float rounding.
    diff = math.remainder(heading - angle, 2 * math.pi)
    assert abs(diff) <= 2 * math.pi / 2**32 + abs(angle) * 1e-15
