"""Link budget from the catalogue: 1 kHz poses fit the serial and CAN limits of the issue."""

from __future__ import annotations

import random

import pytest

from protocol import CAN_MESSAGES, StreamContent, encode_can
from protocol.linkload import can_frame_bits_worst, can_load, serial_frame_bytes, serial_load
from protocol.spec import noise_acceptance_per_byte


def test_pose_stream_serial_load_at_1khz_is_at_most_half_of_921600_baud():
    load = serial_load(1000, 921_600, StreamContent.POSE)
    assert load == serial_frame_bytes("pose") * 10 * 1000 / 921_600
    assert load <= 0.50


def test_pose_stream_can_load_at_1khz_is_at_most_40_percent_of_1mbit():
    load = can_load(1000, 1_000_000, StreamContent.POSE)
    assert load <= 0.40


def _crc15(bits: list[int]) -> list[int]:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599  # CAN CRC-15 polynomial (ISO 11898-1)
    return [(crc >> (14 - i)) & 1 for i in range(15)]


def _stuffed_bits(can_id: int, data: bytes) -> int:
    """Bits on the bus of a real frame, by stuffing its actual bit string."""
    bits = [0]  # SOF
    bits += [(can_id >> (10 - i)) & 1 for i in range(11)]
    bits += [0, 0, 0]  # RTR, IDE, r0
    bits += [(len(data) >> (3 - i)) & 1 for i in range(4)]
    for byte in data:
        bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    bits += _crc15(bits)
    stuffed, run, last = 0, 0, None
    for b in bits:
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            stuffed += 1
            last, run = 1 - b, 1  # the stuff bit is the complement and starts a new run
    return len(bits) + stuffed + 13


@pytest.mark.parametrize("msg", [m for m in CAN_MESSAGES if m.fields], ids=lambda m: m.name)
def test_worst_case_bound_covers_real_frames(msg):
    rnd = random.Random(msg.offset)
    worst = can_frame_bits_worst(msg.dlc)
    unstuffed = 47 + 8 * msg.dlc
    zeros = {f.name: 0 for f in msg.fields}
    cases = [encode_can(msg.name, zeros, 0, scaled=False)]
    for _ in range(300):
        raw = {f.name: rnd.randint(f.raw_min, f.raw_max) for f in msg.fields}
        cases.append(encode_can(msg.name, raw, rnd.randint(0, 0x7F0), scaled=False))
    lengths = [_stuffed_bits(can_id, data) for can_id, data in cases]
    assert max(lengths) <= worst
    # Runs of equal bits do get stuffed (the all-zero frame has many), so the check is real.
    assert lengths[0] >= unstuffed + 8


def test_full_frame_is_135_bits():
    assert can_frame_bits_worst(8) == 135 and can_frame_bits_worst(0) == 55


def test_random_noise_acceptance_below_1e9_per_byte():
    assert noise_acceptance_per_byte() < 1e-9
