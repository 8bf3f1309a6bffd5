"""Gyro frames: CRC against crcmod, byte timing, summed angles, ARW, faults."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import crcmod.predefined
import numpy as np
import pytest

from firmware_model.world import FRAME_BYTES, World, encode_frames, profile_from_dict

CLOCK = 168_000_000
CRC = crcmod.predefined.mkCrcFun("crc-32-mpeg")
#: One real Format A frame from a public KVH driver's unit test (its provenance is in the file).
REF = Path(__file__).resolve().parents[1] / "data" / "kvh-format-a-frame.json"


def frames_of(chunk) -> list[bytes]:
    data = chunk.gyro_bytes()
    assert len(data) % FRAME_BYTES == 0
    return [data[i : i + FRAME_BYTES] for i in range(0, len(data), FRAME_BYTES)]


def gz_of(frames: list[bytes]) -> np.ndarray:
    return np.array([struct.unpack(">f", f[12:16])[0] for f in frames])


def test_known_answer_frame_from_the_reference():
    ref = json.loads(REF.read_text())
    f = ref["fields"]
    out = encode_frames(
        np.array([f["gyro_xyz_float32_be"]]), np.array([f["accel_xyz_float32_be_g"]]),
        np.array([f["status"]], np.uint8), np.array([f["sequence"]], np.uint8),
        np.array([f["temperature_c"]], np.int16),
    )  # fmt: skip
    assert out.tobytes().hex().upper() == ref["hex"]


def test_every_frame_passes_crcmod_and_has_the_documented_layout():
    w = World("spin", "paper", seed=2)
    c = w.run(duration_s=6.0)
    frames = frames_of(c)
    assert len(frames) == c.frame_sample_cycle.size == 6000 - 1  # the 6000th starts after 6 s
    for i, f in enumerate(frames):
        assert f[:4] == b"\xfe\x81\xff\x55"
        assert CRC(f[:32]) == struct.unpack(">I", f[32:])[0]
        assert f[28] & 0x88 == 0 and f[28] == 0x77
        assert f[29] == i % 128
        assert struct.unpack(">h", f[30:32])[0] == 35  # paper: 35 degC, +0.2 degC/min


def test_byte_times_follow_8n1_at_the_configured_baud():
    w = World("idle", "paper", seed=0)
    c = w.advance(CLOCK // 100)  # 10 ms
    starts = c.frame_start_cycle
    latency = round(300e-6 * CLOCK)
    assert np.array_equal(c.frame_sample_cycle, np.arange(1, 10) * (CLOCK // 1000))
    assert np.array_equal(starts, c.frame_sample_cycle + latency)
    expect = (starts[:, None] + (np.arange(1, 37) * 10 * CLOCK) // 921_600).ravel()
    expect = expect[expect < c.end_cycle]
    assert np.array_equal(c.gyro_cycle, expect)
    assert np.all(np.diff(c.gyro_cycle) > 0)


def test_ideal_gyro_sums_to_the_true_heading_change():
    c = World("spin", "ideal", seed=0).run()
    total = gz_of(frames_of(c)).astype(np.float64).sum()
    assert total == pytest.approx(c.end.heading_rad - 0.0, abs=1e-5)
    per_frame = np.abs(gz_of(frames_of(c)) - c.frame_true_dtheta_rad)
    # Only float32 rounding separates a frame from the truth.
    assert np.all(per_frame <= np.abs(c.frame_true_dtheta_rad) * 2**-23 + 1e-30)


def test_paper_gyro_integral_error_under_one_degree_over_the_fig8_rotations():
    """Bias estimated over the still start (as the firmware does), then integrate."""
    w = World("spin", "paper", seed=7)
    c = w.run()
    gz = gz_of(frames_of(c)).astype(np.float64)
    t = c.frame_sample_cycle / CLOCK
    still = t <= 2.0
    bias_per_frame = gz[still].mean()
    heading = np.cumsum(gz - bias_per_frame)
    truth_at = np.interp(c.frame_sample_cycle, c.truth_cycle, c.truth_heading_rad)
    truth_at -= truth_at[0] - c.frame_true_dtheta_rad[0]
    err_deg = np.degrees(np.abs(heading - truth_at))
    assert err_deg.max() < 1.0
    # The error model is real: it is not zero (scale 300 ppm over 630 deg ~ 0.19 deg).
    assert err_deg.max() > 0.05


def test_long_still_run_shows_the_configured_angle_random_walk():
    w = World("idle", "paper", seed=21)
    c = w.run(duration_s=60.0)
    gz = gz_of(frames_of(c)).astype(np.float64)
    rate = gz * 1000.0  # rad/s, 1 kHz frames
    m = 100  # clusters of 0.1 s
    n = rate.size // m
    means = rate[: n * m].reshape(n, m).mean(axis=1)
    adev = math.sqrt(0.5 * np.mean(np.diff(means) ** 2))
    arw_dpsh = adev * math.sqrt(m / 1000.0) * 180 / math.pi * 60
    assert arw_dpsh == pytest.approx(0.012, rel=0.10)


def test_scale_factor_and_bias_show_in_the_sums(profile_dict):
    prof = profile_from_dict(
        profile_dict("ideal", gyro__scale_error_ppm=5000.0, gyro__bias_dph=360.0), "p"
    )
    c = World("spin", prof, seed=0).run()
    total = gz_of(frames_of(c)).astype(np.float64).sum()
    true = float(np.sum(c.frame_true_dtheta_rad))
    n = c.frame_sample_cycle.size
    bias = math.radians(360.0) / 3600.0 * 1e-3 * n
    assert total == pytest.approx(1.005 * true + bias, abs=1e-5)


def test_runtime_faults_crc_drop_stuck_stop_resume():
    w = World("idle", "ideal", seed=0)
    ms = CLOCK // 1000
    w.advance(10 * ms)
    w.inject_gyro_fault("crc", 3)
    c1 = w.advance(20 * ms)
    w.inject_gyro_fault("drop", 2)
    c2 = w.advance(30 * ms)
    w.inject_gyro_fault("stuck", 2)
    c3 = w.advance(40 * ms)
    w.inject_gyro_fault("stop")
    c4 = w.advance(60 * ms)
    w.inject_gyro_fault("resume")
    c5 = w.advance(70 * ms)
    all_frames = []
    for ch in (c1, c2, c3, c4, c5):
        data = ch.gyro_bytes()
        # Frames can straddle windows: reassemble the stream first.
        all_frames.append(data)
    stream = b"".join(all_frames)
    # The frames of c1 carrying bad CRCs are the first three whose start is at or after 10 ms.
    bad = [
        i for i in range(0, len(stream) - 35, 36)
        if CRC(stream[i : i + 32]) != struct.unpack(">I", stream[i + 32 : i + 36])[0]
    ]  # fmt: skip
    assert len(bad) == 3
    seqs = [stream[i + 29] for i in range(0, len(stream) - 35, 36)]
    diffs = np.diff(seqs) % 128
    # Two frames dropped: a gap of three. Stuck for two frames: two repeats, then the counter
    # (which kept counting) shows a gap of three too.
    assert list(diffs).count(3) == 2
    assert list(diffs).count(0) == 2
    assert c4.gyro_value.size <= 36  # only the tail of a frame begun before the stop
    assert c5.frame_fault.size == 10 and not np.any(c5.frame_fault[1:])
    with pytest.raises(ValueError):
        w.inject_gyro_fault("explode")


@pytest.mark.parametrize("m", [0, 1, 2, 7, 32, 33])
def test_row_crcs_by_position_tables_are_crcmods(m: int) -> None:
    """The vectorised CRC (a table per byte position, XORed across the row) gives the value
    of crcmod's byte-serial CRC-32/MPEG-2 for any row length and count, including none."""
    from firmware_model.world._kvh import crc32_mpeg2_rows

    crc = crcmod.predefined.mkCrcFun("crc-32-mpeg")
    rng = np.random.Generator(np.random.PCG64(m))
    for n in (0, 1, 5, 100):
        rows = rng.integers(0, 256, (n, m), dtype=np.uint8)
        got = crc32_mpeg2_rows(rows)
        assert got.dtype == np.uint32 and got.shape == (n,)
        assert got.tolist() == [crc(bytes(row)) for row in rows]
    ones = np.full((3, m), 0xFF, np.uint8)  # (every bit of every byte set)
    assert crc32_mpeg2_rows(ones).tolist() == [crc(b"\xff" * m)] * 3
