"""The device's byte-level request parser and the link's byte layouts on the device side."""

from __future__ import annotations

import random
import zlib

import pytest
from fuzzing import fuzz
from hypothesis import given
from hypothesis import strategies as st

from firmware_model.firmware import _devcosts as device_costs
from firmware_model.firmware._reqparser import RequestParser
from firmware_model.firmware._wire import (
    HDLC_TABLE,
    can_pose_frames,
    can_raw,
    can_velocity,
    crc32_hdlc,
    mm_from_um,
    pose_frame,
    raw_frame,
    velocity_frame,
)
from protocol import BY_NAME, BY_TYPE, StreamDecoder, decode, encode, encode_can


def test_hdlc_crc_is_zlibs() -> None:
    rng = random.Random(5)
    assert crc32_hdlc(b"123456789") ^ 0xFFFFFFFF == 0xCBF43926  # the published check value
    for _ in range(200):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(80)))
        assert crc32_hdlc(data) ^ 0xFFFFFFFF == zlib.crc32(data)
    assert len(HDLC_TABLE) == 256


def _parse(data: bytes) -> tuple[RequestParser, StreamDecoder, list]:
    parser = RequestParser()
    for b in data:
        parser.feed_byte(b)
    ref = StreamDecoder()
    frames = ref.feed(data)
    return parser, ref, frames


def _stream(rng: random.Random, n: int) -> bytes:
    out = bytearray()
    names = ["ping", "get_config", "set_config", "set_pose", "reset", "save_config"]
    for i in range(n):
        r = rng.random()
        if r < 0.25:
            out += bytes(rng.randrange(256) for _ in range(rng.randrange(12)))
        elif r < 0.35:  # false syncs with plausible and oversize lengths
            out += b"\xa5\x5a\x01" + bytes([rng.choice((3, 70, 200))])
        name = rng.choice(names)
        fields = {f.name: rng.randrange(f.raw_min, f.raw_max + 1) for f in BY_NAME[name].fields}
        f = bytearray(encode(name, fields, seq=i & 0xFF, scaled=False))
        if rng.random() < 0.2:
            f[rng.randrange(len(f))] ^= 1 << rng.randrange(8)
        if rng.random() < 0.1:
            f = f[: rng.randrange(len(f))]  # cut short: the next frame must still be found
        out += f
    return bytes(out)


@pytest.mark.parametrize("seed", range(4))
def test_parser_finds_exactly_the_frames_of_the_reference_decoder(seed: int) -> None:
    data = _stream(random.Random(seed), 300)
    parser, ref, frames = _parse(data)
    assert len(frames) > 150
    got = [(f.type_id, f.seq, f.payload) for f in parser.frames]
    want = [(BY_NAME[f.type].type_id, f.seq, encode(f.type, f.fields, f.seq)[6:-4]) for f in frames]
    assert got == want
    c = parser.counters
    assert (c.frames, c.crc_errors, c.oversize, c.bytes_skipped, c.bytes_in) == (
        ref.stats.frames,
        ref.stats.crc_errors,
        ref.stats.oversize,
        ref.stats.bytes_skipped,
        ref.stats.bytes_in,
    )


@fuzz(150)
@given(st.binary(max_size=300), st.integers(0, 255))
def test_parser_never_skips_a_good_frame_after_garbage(garbage: bytes, seq: int) -> None:
    good = encode("ping", {"token": 0xDEADBEEF}, seq)
    parser, _ref, frames = _parse(garbage + good + good)
    assert [(f.type_id, f.seq, f.payload) for f in parser.frames[-2:]] == [
        (0x40, seq, good[6:10])
    ] * 2
    known = [
        (f.type_id, f.seq)
        for f in parser.frames
        if f.version == 1 and f.type_id in BY_TYPE and len(f.payload) >= BY_TYPE[f.type_id].size
    ]
    assert known == [(BY_NAME[f.type].type_id, f.seq) for f in frames]


def test_parser_hands_on_unknown_types_and_versions() -> None:
    """Unlike the host's decoder, the device sees CRC-valid frames of unknown type / version:
    it must answer them (UNKNOWN_TYPE) or count them."""
    from protocol.framing import encode_raw_payload

    weird = encode_raw_payload(0x5E, b"\x01\x02", seq=9)
    v2 = bytearray(encode("ping", {"token": 1}, 3))
    v2[2] = 2
    v2[-4:] = zlib.crc32(bytes(v2[:-4])).to_bytes(4, "little")
    parser, ref, frames = _parse(weird + bytes(v2))
    assert [(f.type_id, f.version) for f in parser.frames] == [(0x5E, 1), (0x40, 2)]
    assert frames == [] and ref.stats.unknown_type == 1 and ref.stats.bad_version == 1


def test_parser_costs_follow_the_declared_paths() -> None:
    p = RequestParser()
    cost = sum(p.feed_byte(b) for b in encode("ping", {"token": 5}, 1))
    c = device_costs.HOST_RX
    # 2 sync bytes hunted, 4 header + 4 payload bytes with CRC, 4 CRC bytes, one completion
    assert cost == 2 * c.hunt + 8 * c.collect + 4 * c.crc_byte + c.complete
    assert p.feed_byte(0x00) == c.hunt


def test_serial_frames_match_protocols_encoder() -> None:
    rng = random.Random(2)
    for _ in range(100):
        pose = [rng.randrange(2**32), rng.randrange(2**32), rng.randrange(2**16)] + [
            rng.randrange(-(2**31), 2**31) for _ in range(3)
        ]
        mine = pose_frame(7, *pose)
        names = BY_NAME["pose"].field_names
        assert mine == encode("pose", dict(zip(names, pose, strict=True)), 7, scaled=False)
        vel = [rng.randrange(2**32)] + [rng.randrange(-(2**31), 2**31) for _ in range(3)]
        names = BY_NAME["velocity"].field_names
        assert velocity_frame(8, *vel) == encode(
            "velocity", dict(zip(names, vel, strict=True)), 8, scaled=False
        )
        raw = [rng.randrange(2**32)] + [rng.randrange(-(2**31), 2**31) for _ in range(3)]
        raw += [rng.randrange(2**16) for _ in range(3)]
        names = BY_NAME["raw"].field_names
        assert (
            decode(raw_frame(9, *raw)).fields
            == decode(encode("raw", dict(zip(names, raw, strict=True)), 9, scaled=False)).fields
        )


def test_can_payloads_match_protocols_encoder() -> None:
    rng = random.Random(3)
    for _ in range(100):
        seq = rng.randrange(2**32)
        t = rng.randrange(2**32)
        status = rng.randrange(2**16)
        x, y, h = (rng.randrange(-(2**31), 2**31) for _ in range(3))
        a, b, c = can_pose_frames(seq, t, status, x, y, h)
        s8 = seq & 0xFF
        assert a == encode_can("pose_a", {"seq": s8, "x_m": x, "status": status}, scaled=False)[1]
        want_b = {"seq": s8, "y_m": y, "t_us": t & 0xFFFFFF}
        assert b == encode_can("pose_b", want_b, scaled=False)[1]
        assert c == encode_can("pose_c", {"seq": s8, "heading_rad": h}, scaled=False)[1]
        vx, vy, w = (rng.randrange(-40_000_000, 40_000_000) for _ in range(3))
        want_v = {"seq": s8, "vx_mps": mm_from_um(vx), "vy_mps": mm_from_um(vy),
                  "omega_radps": mm_from_um(w)}  # fmt: skip
        assert can_velocity(seq, vx, vy, w) == encode_can("velocity", want_v, scaled=False)[1]
        cx, cy = (rng.randrange(-(2**31), 2**31) for _ in range(2))
        enc, gyro = can_raw(seq, cx, cy, h)
        dec = encode_can(
            "raw_enc",
            {"seq": s8, "count_x": ((cx + 2**23) % 2**24) - 2**23,
             "count_y": ((cy + 2**23) % 2**24) - 2**23},
            scaled=False,
        )  # fmt: skip
        assert enc == dec[1]
        assert gyro == encode_can("raw_gyro", {"seq": s8, "gyro_sum_rad": h}, scaled=False)[1]


def test_velocity_to_int16_mm_rounds_half_up_and_saturates() -> None:
    assert [mm_from_um(v) for v in (499, 500, -500, -501, 1499, 1500)] == [0, 1, 0, -1, 1, 2]
    assert mm_from_um(10**9) == 32767 and mm_from_um(-(10**9)) == -32768
