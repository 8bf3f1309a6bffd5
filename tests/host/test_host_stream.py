"""Stream assembly: unwrapping, gaps, duplicates, restarts and part attachment, link-free."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from host._link import PosePart, RawPart, VelocityPart
from host._stream import StreamAssembler, unwrap
from protocol import StreamContent

STEP_US = 1000


def _pose(seq: int, t_us: int, *, can: bool = False, status: int = 2) -> PosePart:
    if can:
        return PosePart(seq & 0xFF, 8, t_us & 0xFFFFFF, 24, status, 1.0, 2.0, 0.5)
    return PosePart(seq & 0xFFFFFFFF, 32, t_us & 0xFFFFFFFF, 32, status, 1.0, 2.0, 0.5)


def _feed_steps(
    asm: StreamAssembler, steps: list[int], *, can: bool, t0_us: int = 0, divider: int = 1
) -> list[int]:
    """Feed poses of the given pose_seq numbers (device time = seq * divider * ΔT); return
    the delivered seqs."""
    out = []
    for step in steps:
        t_us = t0_us + step * divider * STEP_US
        rx = 100.0 + t_us * 1e-6  # the host receives each pose 0 s after it was made
        out += [p.seq for p in asm.feed(_pose(step, t_us, can=can), rx)]
        out += [p.seq for p in asm.flush_due(rx + 1.0)]
    return out


def test_unwrap_picks_the_nearest_congruent_value() -> None:
    assert unwrap(5, 8, 250) == 261
    assert unwrap(250, 8, 261) == 250
    assert unwrap(0, 32, 2**32 - 1) == 2**32
    assert unwrap(3, 8, 0, hint=1000) == 1027  # 1027 = 3 + 4 * 256 is nearest 1000


def test_serial_counters_unwrap_across_32_bits() -> None:
    asm = StreamAssembler(step_us=STEP_US, divider=1)
    t0 = 2**32 - 5 * STEP_US  # device time wraps within the run
    steps = list(range(2**32 - 5, 2**32 + 5))  # and so does pose_seq
    poses = []
    for step in steps:
        t_us = t0 + (step - steps[0]) * STEP_US
        poses += asm.feed(_pose(step, t_us), 100.0 + (step - steps[0]) * 1e-3)
    seqs = [p.seq for p in poses]
    assert seqs == steps
    assert [p.t_device_us for p in poses] == [t0 + i * STEP_US for i in range(len(steps))]
    assert asm.stats.lost == 0


def test_can_gap_longer_than_the_sequence_byte_is_counted_from_device_time() -> None:
    asm = StreamAssembler(step_us=STEP_US, divider=1)
    seqs = _feed_steps(asm, [0, 1, 2, 1002, 1003], can=True)
    assert seqs == [0, 1, 2, 1002, 1003]
    assert asm.stats.lost == 999


def test_can_gap_longer_than_the_time_field_is_counted_from_host_time() -> None:
    # 40 s > 2**24 µs (16.8 s): the 24-bit time wraps twice during the gap.
    asm = StreamAssembler(step_us=STEP_US, divider=1)
    seqs = _feed_steps(asm, [0, 1, 40_001, 40_002], can=True)
    assert seqs == [0, 1, 40_001, 40_002]
    assert asm.stats.lost == 39_999


def test_every_gap_is_a_loss_whatever_the_divider() -> None:
    asm = StreamAssembler(step_us=STEP_US)  # divider unknown: pose_seq is +1 per pose anyway
    seqs = _feed_steps(asm, [0, 1, 2, 5, 6], can=False)
    assert seqs == [0, 1, 2, 5, 6]
    assert asm.stats.lost == 2


def test_can_gap_with_a_divider_counts_poses_not_steps() -> None:
    # Divider 10: a pose every 10 ms. 600 poses lost over 6 s: more than the 8-bit byte.
    asm = StreamAssembler(step_us=STEP_US, divider=10)
    seqs = []
    for seq in [0, 1, 2, 603, 604]:
        t_us = 5_000_000 + seq * 10 * STEP_US
        rx = 100.0 + t_us * 1e-6
        seqs += [p.seq for p in asm.feed(_pose(seq, t_us, can=True), rx)]
        seqs += [p.seq for p in asm.flush_due(rx + 1.0)]
    assert seqs == [0, 1, 2, 603, 604]
    assert asm.stats.lost == 600


def test_duplicates_and_late_poses_are_dropped() -> None:
    asm = StreamAssembler(step_us=STEP_US, divider=1)
    seqs = _feed_steps(asm, [0, 1, 1, 3, 2, 4, 4, 5], can=False)
    assert seqs == [0, 1, 3, 4, 5]
    assert asm.stats.duplicates == 3 and asm.stats.lost == 1


def test_a_restart_is_recognised_not_counted_as_loss() -> None:
    asm = StreamAssembler(step_us=STEP_US, divider=1)
    out = _feed_steps(asm, list(range(5000, 5010)), can=False)
    out += _feed_steps(asm, [0, 1, 2], can=False, t0_us=0)  # time back by 5 s
    assert out == [*range(5000, 5010), 0, 1, 2]
    assert asm.stats.restarts == 1 and asm.stats.lost == 0 and asm.stats.duplicates == 0


def test_anchor_gives_full_device_time_and_a_restart_drops_it() -> None:
    up_us = 3 * 3600 * 10**6  # 3 h of uptime: the 32-bit t_us has wrapped twice
    asm = StreamAssembler(step_us=STEP_US, divider=1)
    asm.anchor(up_us, 10.0)
    (p,) = asm.feed(_pose(7, up_us + 2000), 10.002)
    assert p.t_device_us == up_us + 2000
    asm.feed(_pose(8, up_us + 3000), 10.003)
    (q,) = asm.feed(_pose(0, 1000), 10.004) + asm.flush_due(11.0)  # rebooted
    assert (q.seq, q.t_device_us) == (0, 1000) and asm.stats.restarts == 1


def test_velocity_after_or_before_its_pose_is_attached() -> None:
    asm = StreamAssembler(step_us=STEP_US, divider=1)
    asm.set_content(StreamContent.POSE | StreamContent.VELOCITY)
    assert asm.feed(_pose(1, 1000), 0.0) == []  # held for its velocity
    (p1,) = asm.feed(VelocityPart(1, 32, 0.1, 0.2, 0.3), 0.0)
    assert p1.velocity is not None and p1.velocity.vy_mps == 0.2
    assert asm.feed(VelocityPart(2, 32, 0.4, 0.5, 0.6), 0.001) == []  # before its pose
    (p2,) = asm.feed(_pose(2, 2000), 0.001)
    assert p2.velocity is not None and p2.velocity.vx_mps == 0.4


def test_a_missing_part_releases_the_pose_after_the_hold_time() -> None:
    asm = StreamAssembler(step_us=STEP_US, divider=1, hold_s=0.003)
    asm.set_content(StreamContent.POSE | StreamContent.RAW, link="can")
    assert asm.feed(_pose(7, 7000, can=True), 10.0) == []
    assert asm.feed(RawPart(7, 8, count_x=5, count_y=-3, count_bits=24), 10.0) == []
    assert asm.flush_due(10.002) == []
    (pose,) = asm.flush_due(10.0031)
    assert pose.raw is not None and (pose.raw.count_x, pose.raw.count_y) == (5, -3)
    assert pose.raw.gyro_sum_rad is None and asm.stats.incomplete == 1


def test_can_raw_counters_unwrap_past_24_bits() -> None:
    asm = StreamAssembler(step_us=STEP_US, divider=1)
    asm.set_content(StreamContent.POSE | StreamContent.RAW, link="can")
    counts = [2**23 - 10, 2**23 + 10, 2**23 + 5000]
    got = []
    for i, c in enumerate(counts):
        wrapped = (c + 2**23) % 2**24 - 2**23  # what an i24 field carries
        asm.feed(_pose(i, i * STEP_US, can=True), i * 1e-3)
        asm.feed(RawPart(i, 8, count_x=wrapped, count_y=-wrapped, count_bits=24), i * 1e-3)
        (pose,) = asm.feed(RawPart(i, 8, gyro_sum_rad=0.1), i * 1e-3)
        assert pose.raw is not None
        got.append((pose.raw.count_x, pose.raw.count_y))
    assert got == [(c, -c) for c in counts]


_ops = st.lists(st.sampled_from(["send", "drop", "dup", "swap"]), min_size=1, max_size=300)


@settings(max_examples=150, deadline=None)
@given(ops=_ops, can=st.booleans(), divider=st.sampled_from([1, 2, 5]))
def test_any_mix_of_loss_duplication_and_swaps(ops: list[str], can: bool, divider: int) -> None:
    """Delivered poses rise strictly, are a subset of those sent, and gaps are counted."""
    sent: list[int] = []
    step = 0
    pending_swap: int | None = None
    for op in ops:
        step += 1
        if op == "drop":
            continue
        if op == "swap" and pending_swap is None:
            pending_swap = step
            continue
        sent.append(step)
        if op == "dup":
            sent.append(step)
        if pending_swap is not None:
            sent.append(pending_swap)  # arrives after a newer one: must be dropped
            pending_swap = None
    asm = StreamAssembler(step_us=STEP_US, divider=divider)
    out = _feed_steps(asm, sent, can=can, divider=divider)
    assert out == sorted(set(out)), "delivered out of order or twice"
    assert set(out) <= set(sent)
    if out:
        expected = set(range(out[0], out[-1] + 1))
        assert asm.stats.lost == len(expected - set(out))
    assert asm.stats.poses == len(out)
