"""CRC-32/MPEG-2, the reference frame, and the byte/chunk-fed gyro receiver."""

from __future__ import annotations

import json
import random
import struct
from pathlib import Path

import crcmod.predefined
import pytest
from fuzzing import fuzz
from hypothesis import given
from hypothesis import strategies as st

from firmware_model.firmware import (
    GyroFrame,
    GyroReceiver,
    crc32_mpeg2,
    decode_frame,
    encode_frame,
    f32_to_ba64,
)
from firmware_model.firmware import _costs as costs
from firmware_model.firmware._crc import crc32_mpeg2_run
from firmware_model.firmware._gyro import HEADER
from protocol.catalogue import StatusFlag

#: One real Format A frame from a public KVH driver's unit test (its provenance is in the file).
REFERENCE = Path(__file__).resolve().parents[1] / "data" / "kvh-format-a-frame.json"
CRCMOD = crcmod.predefined.mkPredefinedCrcFun("crc-32-mpeg")


def _word(value: float) -> int:
    return int.from_bytes(struct.pack(">f", value), "big")


def _frame(seq: int, yaw: float, status: int = 0x77, gyro_x: float = 1e-5) -> bytes:
    return encode_frame(
        GyroFrame((_word(gyro_x), _word(-2e-5), _word(yaw)), (0, 0, _word(1.0)), status, seq, 40)
    )


class _Sink:
    def __init__(self) -> None:
        self.deltas: list[int] = []

    def __call__(self, delta: int) -> int:
        self.deltas.append(delta)
        return 7


@given(st.binary(max_size=300))
def test_crc_matches_crcmod(data: bytes) -> None:
    assert crc32_mpeg2(data) == CRCMOD(data)


@given(st.binary(max_size=40), st.integers(0, 2**32 - 1))
def test_crc_run_continues_any_register(data: bytes, register: int) -> None:
    assert crc32_mpeg2_run(data, register) == crc32_mpeg2(data, register)


def test_crc_check_value() -> None:
    assert crc32_mpeg2(b"123456789") == 0x0376E6E7  # catalogued check value of CRC-32/MPEG-2


@pytest.fixture(scope="module")
def reference() -> dict:
    return json.loads(REFERENCE.read_text())


def test_reference_frame_known_answer(reference: dict) -> None:
    raw = bytes.fromhex(reference["hex"])
    fields = reference["fields"]
    assert crc32_mpeg2(raw[:32]) == int(fields["crc32_mpeg2_over_bytes_0_31"], 16)
    frame = decode_frame(raw)
    floats = [struct.unpack(">f", w.to_bytes(4, "big"))[0] for w in frame.gyro_words]
    assert floats == pytest.approx(fields["gyro_xyz_float32_be"], rel=1e-7)
    accel = [struct.unpack(">f", w.to_bytes(4, "big"))[0] for w in frame.accel_words]
    assert accel == pytest.approx(fields["accel_xyz_float32_be_g"], rel=1e-7)
    assert (frame.status, frame.sequence, frame.temperature_c) == (
        fields["status"],
        fields["sequence"],
        fields["temperature_c"],
    )
    assert encode_frame(frame) == raw


def test_reference_frame_is_accepted(reference: dict) -> None:
    raw = bytes.fromhex(reference["hex"])
    sink = _Sink()
    rx = GyroReceiver(sink)
    cycles = sum(rx.feed_byte(b) for b in raw)
    assert sink.deltas == [f32_to_ba64(decode_frame(raw).gyro_words[2])]
    assert rx.counters.frames_ok == 1 and rx.counters.frames_bad == 0
    expected = (
        4 * costs.RX_HUNT.cycles
        + 32 * costs.RX_COLLECT.cycles
        + costs.FRAME_CHECK.cycles
        + costs.FRAME_ACCEPT.cycles
        + 7
    )
    assert cycles == expected


def test_clean_stream_every_frame_in_order() -> None:
    frames = [_frame(s % 128, 1e-4 * s) for s in range(300)]
    sink = _Sink()
    rx = GyroReceiver(sink)
    rx.feed_chunk(b"".join(frames))
    assert sink.deltas == [f32_to_ba64(_word(1e-4 * s)) for s in range(300)]
    assert rx.counters.seq_gaps == 0 and rx.counters.frames_bad == 0


def _noisy_stream(seed: int, *, false_starts: bool = False) -> bytes:
    """20 frames with garbage between them, some with a flipped bit (and, with
    ``false_starts``, some with the start of a frame and a header before them)."""
    rng = random.Random(seed)
    parts = []
    for s in range(20):
        parts.append(bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 5))))
        f = bytearray(_frame(s, rng.uniform(-0.01, 0.01)))
        if rng.random() < 0.2:
            f[rng.randrange(36)] ^= 1 << rng.randrange(8)
        if false_starts and rng.random() < 0.1:
            f = f[: rng.randrange(36)] + HEADER + f
        parts.append(bytes(f))
    return b"".join(parts)


@fuzz(60)
@given(st.lists(st.integers(1, 50), min_size=1, max_size=80), st.integers(0, 2**32))
def test_chunked_equals_bytewise(cuts: list[int], seed: int) -> None:
    stream = _noisy_stream(seed)
    a_sink, b_sink = _Sink(), _Sink()
    a, b = GyroReceiver(a_sink), GyroReceiver(b_sink)
    for byte in stream:
        a.feed_byte(byte)
    pos = 0
    for cut in cuts:
        b.feed_chunk(stream[pos : pos + cut])
        pos += cut
    b.feed_chunk(stream[pos:])
    assert a_sink.deltas == b_sink.deltas
    assert a.counters == b.counters


def _byte_inside_frames(sink: _Sink) -> GyroReceiver:
    """The chunk path with the bytes inside a frame taken one by one (as before the bulk
    collect): the reference the bulk collect is compared with (a subclass of the receiver,
    so the test is marked ``pure_python``)."""

    class _ByteInsideFrames(GyroReceiver):
        def _collect(self, data: bytes, at: int, k: int) -> int:
            return sum(self._consume(byte) for byte in data[at : at + k])

    return _ByteInsideFrames(sink)


@pytest.mark.pure_python
@fuzz(60)
@given(st.lists(st.integers(1, 50), min_size=1, max_size=80), st.integers(0, 2**32))
def test_bulk_collect_costs_what_the_byte_path_costs(cuts: list[int], seed: int) -> None:
    """Inside a frame the chunk path takes the bytes at once: the same cycles, the same
    chunk terms, deltas and counters per chunk as bytes taken one by one (the C core's loop)."""
    stream = _noisy_stream(seed, false_starts=True)
    a_sink, b_sink = _Sink(), _Sink()
    a, b = _byte_inside_frames(a_sink), GyroReceiver(b_sink)
    pos = 0
    for cut in [*cuts, len(stream)]:
        chunk = stream[pos : pos + cut]
        pos += cut
        assert a.feed_chunk(chunk) == b.feed_chunk(chunk)
        assert a.chunk_terms == b.chunk_terms
        assert a.buffered == b.buffered
    assert a_sink.deltas == b_sink.deltas
    assert a.counters == b.counters


@fuzz(80)
@given(st.binary(max_size=400))
def test_garbage_never_raises_and_is_never_accepted(data: bytes) -> None:
    sink = _Sink()
    rx = GyroReceiver(sink)
    rx.feed_chunk(data)
    # a random stream passes a 32-bit CRC with probability ~2^-32 per candidate
    assert sink.deltas == []


@fuzz(60)
@given(st.binary(max_size=120), st.integers(0, 35))
def test_false_header_never_hides_a_good_frame(garbage: bytes, cut: int) -> None:
    """A false header just before a frame: the frame is still found (backtracking)."""
    good = _frame(5, 0.002)
    stream = garbage + HEADER + good[4 : 4 + cut] + good
    sink = _Sink()
    rx = GyroReceiver(sink)
    rx.feed_chunk(stream)
    assert sink.deltas == [f32_to_ba64(_word(0.002))]


def test_each_refusal_reason_is_counted_and_latched() -> None:
    sink = _Sink()
    rx = GyroReceiver(sink)
    rx.feed_chunk(_frame(0, 0.001))
    corrupt = bytearray(_frame(1, 0.001))
    corrupt[12] ^= 0x10
    cases = [
        (bytes(corrupt), "crc_errors"),
        (_frame(1, 0.001, status=0xF7), "format_errors"),  # bit 7 set
        (_frame(2, float("nan")), "value_errors"),
        (_frame(3, 0.001, gyro_x=float("inf")), "value_errors"),  # any float, not only yaw
        (_frame(4, 1.0), "value_errors"),  # 1 rad in one frame: out of range
        (_frame(5, 0.001, status=0x73), "status_errors"),  # yaw gyro not valid
        (_frame(6, 0.001), None),
        (_frame(6, 0.001), "stuck"),
    ]
    for data, reason in cases:
        before = rx.counters.as_dict()
        rx.clear_latched()
        rx.feed_chunk(data)
        after = rx.counters.as_dict()
        if reason is None:
            assert after["frames_ok"] == before["frames_ok"] + 1
            assert not rx.bad_latched
        else:
            assert after[reason] == before[reason] + 1, reason
            assert after["frames_bad"] == before["frames_bad"] + 1
            assert after["frames_ok"] == before["frames_ok"]
            assert rx.bad_latched
    assert len(sink.deltas) == 2


def test_status_fault_follows_the_last_frame() -> None:
    rx = GyroReceiver(_Sink())
    rx.feed_chunk(_frame(0, 0.0, status=0x73))
    assert rx.status_fault and rx.last_frame is not None and not rx.last_frame.gyro_valid(2)
    assert rx.flags() == StatusFlag.GYRO_STATUS | StatusFlag.GYRO_FRAME_BAD
    rx.feed_chunk(_frame(2, 0.0))
    assert not rx.status_fault
    assert rx.flags() == StatusFlag.GYRO_FRAME_BAD | StatusFlag.GYRO_SEQ_GAP
    rx.clear_latched()
    assert rx.flags() == 0


def test_sequence_gaps_are_counted_and_the_frame_kept() -> None:
    sink = _Sink()
    rx = GyroReceiver(sink)
    for seq in (120, 121, 125, 126, 2):  # 122-124 lost, then wrap 127 -> 0, 1 lost
        rx.feed_chunk(_frame(seq, 0.001))
    assert rx.counters.seq_gaps == 2
    assert rx.counters.frames_missed == 3 + 3
    assert rx.gap_latched and len(sink.deltas) == 5
    rx.clear_latched()
    assert not rx.gap_latched


def test_resync_cost_depends_on_the_path() -> None:
    rx = GyroReceiver(_Sink())
    bad = bytearray(_frame(0, 0.001))
    bad[20] ^= 1
    cycles = [rx.feed_byte(b) for b in bad]
    assert (
        cycles[-1] >= costs.RX_COLLECT.cycles + costs.FRAME_CHECK.cycles + costs.RESYNC_BASE.cycles
    )
    assert max(cycles[:-1]) <= max(costs.RX_HUNT.cycles, costs.RX_COLLECT.cycles)
    # chunk path: cheaper per byte than 36 byte interrupts' bodies
    frame = _frame(0, 0.001)
    by_byte = GyroReceiver(_Sink())
    assert GyroReceiver(_Sink()).feed_chunk(frame) < sum(by_byte.feed_byte(b) for b in frame)


def test_yaw_axis_is_selectable() -> None:
    sink = _Sink()
    rx = GyroReceiver(sink, yaw_axis=0)
    rx.feed_chunk(_frame(0, 0.003, gyro_x=0.0005))
    assert sink.deltas == [f32_to_ba64(_word(0.0005))]
    with pytest.raises(ValueError):
        GyroReceiver(yaw_axis=3)
