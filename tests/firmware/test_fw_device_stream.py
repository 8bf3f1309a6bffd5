"""The pose stream: sequence numbers, whole-group drops, latched flags, pairing, CAN, costs."""

from __future__ import annotations

import itertools
import math
import sys
from fractions import Fraction
from pathlib import Path

from firmware_model.firmware import IRQ_PRIORITIES, BoardOptions, Link
from firmware_model.firmware import _costs as costs
from firmware_model.firmware import _devcosts as device_costs
from firmware_model.firmware._wire import MM_CLAMP_HI_UM, MM_CLAMP_LO_UM, mm_from_um
from firmware_model.mcu import CanFrame, Irq
from protocol import DeviceState, StatusFlag

sys.path.insert(0, str(Path(__file__).parent))
from test_fw_device_bench import Board


def _gaps(seqs: list[int]) -> list[int]:
    return [b - a - 1 for a, b in itertools.pairwise(seqs) if b - a != 1]


def test_a_slow_link_drops_whole_groups_and_says_so() -> None:
    # 115 200 baud cannot carry 90 bytes a millisecond: most groups must go.
    board = Board({"bias_time_ms": 0, "stream_content": 7}, options=BoardOptions(host_baud=115_200))
    board.run_ms(200)
    frames = [f for _t, f in board.frames if "pose_seq" in f.fields]
    by_seq: dict[int, list[str]] = {}
    for f in frames:
        by_seq.setdefault(f.fields["pose_seq"], []).append(f.type)
    last = max(by_seq)  # the group on the wire when the run stopped may be incomplete
    complete = [s for s, kinds in by_seq.items() if kinds == ["pose", "velocity", "raw"]]
    assert sorted(s for s in by_seq if s != last) == sorted(complete)  # never part of a group
    seqs = sorted(by_seq)
    lost = sum(_gaps(seqs))
    c = board.fw.counters
    assert lost > 50 and c.poses_dropped >= lost  # every gap is a pose the device dropped
    assert c.poses_scheduled == c.poses_queued + c.poses_dropped
    poses = [f for f in frames if f.type == "pose"]
    for prev, cur in itertools.pairwise(poses):
        gap = cur.fields["pose_seq"] - prev.fields["pose_seq"] > 1
        assert bool(cur.fields["status"] & StatusFlag.TX_OVERFLOW) == gap


def test_latched_flags_appear_in_exactly_one_pose() -> None:
    board = Board({"bias_time_ms": 0})
    board.bad_frames = {30, 31}
    board.dropped_frames = {60}
    board.run_ms(100)
    poses = board.poses()
    bad = [p.fields["t_us"] for p in poses if p.fields["status"] & StatusFlag.GYRO_FRAME_BAD]
    gap = [p.fields["t_us"] for p in poses if p.fields["status"] & StatusFlag.GYRO_SEQ_GAP]
    # frames 30 and 31 (sampled at 30 and 31 ms) are refused when they arrive, during the
    # steps whose poses are stamped 30 and 31 ms; frame 32 then shows that two frames are
    # missing (a sequence gap), and frame 61 that frame 60 never came
    assert bad == [30_000, 31_000]
    assert gap == [32_000, 61_000]
    g = board.fw.rx.counters
    assert (g.crc_errors, g.frames_bad, g.seq_gaps, g.frames_missed) == (2, 2, 2, 3)


def test_a_silent_gyro_is_a_fault_within_the_timeout_and_recovers() -> None:
    board = Board({"bias_time_ms": 0, "gyro_timeout_ms": 10})
    board.silent = (50, 120)  # no frame sampled from 50 ms to 119 ms
    board.run_ms(200)
    states = [(p.fields["t_us"] // 1000, p.fields["status"]) for p in board.poses()]
    fault = [t for t, s in states if s & 3 == DeviceState.FAULT]
    assert all(s & StatusFlag.GYRO_TIMEOUT for t, s in states if t in fault)
    # last frame sampled at 49 ms; 10 silent steps later (documented: within gyro_timeout_ms
    # + one step of the last frame) the device is in FAULT, and READY again with frame 120
    assert fault[0] == 59 and fault[-1] == 119
    assert states[-1][1] & 3 == DeviceState.READY


def test_the_pose_pairs_the_counts_with_the_gyro_frame_of_the_same_interval() -> None:
    """Frame k (sampled at k ms, arriving 0.4 ms later) belongs to the pose stamped k ms."""
    rate = 1.0  # rad/s: 1 mrad per frame
    board = Board({"bias_time_ms": 0, "pose_point": 0}, yaw_rate_radps=rate)
    board.run_ms(50)
    for p in board.poses()[2:]:
        t_ms = p.fields["t_us"] // 1000
        frames = t_ms  # frames 1 .. t_ms (frame 1 is sampled at 1 ms)
        word = float(__import__("numpy").float32(rate * 1e-3))
        assert abs(p.fields["heading_rad"] - frames * word) < 1e-8, p


def _groups(board: Board) -> list[list[CanFrame]]:
    """The CAN frames the board sent, cut into stream groups (each starts at pose_sync or, when
    none leads it, at pose_a)."""
    groups: list[list[CanFrame]] = []
    for _t, f in board.can_frames:
        lead = f.can_id == 0x106 or (
            f.can_id == 0x100 and not (groups and groups[-1][-1].can_id == 0x106)
        )
        if lead or not groups:
            groups.append([])
        groups[-1].append(f)
    return groups


def test_can_stream_sends_whole_groups_in_order_with_pose_sync_every_16th() -> None:
    board = Board({"bias_time_ms": 0, "stream_content": 7}, options=BoardOptions(link=Link.CAN))
    board.run_ms(70)
    groups = _groups(board)[:-1]  # the last group may still be on the bus
    assert len(groups) >= 64
    rx = board.fw.rx.counters
    for group in groups:
        seq = group[-4].data[0]  # pose_c's sequence byte
        ids = [f.can_id for f in group]
        body = [0x100, 0x101, 0x102, 0x103, 0x104, 0x105, 0x107]
        if seq % 16 == 0:
            assert ids == [0x106, *body]
            sync = group[0].data
            pose_seq = int.from_bytes(sync[:4], "little")
            t_us = int.from_bytes(sync[4:], "little")
            assert pose_seq & 0xFF == seq and pose_seq % 16 == 0
            assert t_us & 0xFFFFFF == int.from_bytes(group[2].data[5:8], "little")
        else:
            assert ids == body
        counts = group[-1].data  # raw_counts: seq, gyro_ok, gyro_bad, enc_illegal (u16 LE)
        assert counts[0] == seq
        assert int.from_bytes(counts[3:5], "little") == rx.frames_bad == 0
    assert board.joiner.stats.incomplete == 0 and board.joiner.stats.stale == 0
    poses = board.can_poses
    assert all(p.pose_seq is not None for p in poses if p.seq % 16 == 0)
    assert [p.pose_seq for p in poses if p.pose_seq is not None] == list(
        range(0, 16 * len([p for p in poses if p.pose_seq is not None]), 16)
    )
    seqs = [p.seq for p in poses]
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs))


def test_can_pose_sync_comes_every_second_at_a_low_rate() -> None:
    """At 4 poses a second the sequence rule would give one sync in 4 s: the one-second rule
    gives one with every 4th pose (t_us 1 s after the last sync)."""
    board = Board({"bias_time_ms": 0, "stream_divider": 250}, options=BoardOptions(link=Link.CAN))
    board.run_ms(3400)
    synced = [(p.pose_seq, p.t_us_full) for p in board.can_poses if p.pose_seq is not None]
    assert [s for s, _ in synced] == [0, 4, 8, 12]
    times = [t for _, t in synced]
    assert all(b - a == 1_000_000 for a, b in itertools.pairwise(times))


def test_a_position_beyond_the_int32_field_is_clamped_and_flagged() -> None:
    """The reported point (0.1 m ahead of the odometer origin) circles as the robot turns; set
    it 0.05 m below the field's limit while it points back (heading -pi) and it crosses the
    limit: those poses carry the limit and VALUE_CLAMPED, the others neither."""
    limit_m = (2**31 - 1) * 1e-6
    board = Board({"bias_time_ms": 0, "centre_x_m": 100_000, "pose_point": 1}, yaw_rate_radps=6.0)
    board.run_ms(20)
    board.request("set_pose", {"x_m": limit_m - 0.05, "y_m": 0.0, "heading_rad": -math.pi}, 1)
    board.run_ms(1200)
    after = [p for p in board.poses()[25:]]
    clamped = [p for p in after if p.fields["status"] & StatusFlag.VALUE_CLAMPED]
    at_limit = [p for p in after if round(p.fields["x_m"] * 1e6) == 2**31 - 1]
    assert len(clamped) > 100 and len(after) - len(clamped) > 100
    assert clamped == at_limit


def test_can_overflow_drops_whole_groups() -> None:
    board = Board(
        {"bias_time_ms": 0, "stream_content": 7},
        options=BoardOptions(link=Link.CAN, can_bitrate=250_000),
    )
    board.run_ms(150)
    c = board.fw.counters
    assert c.poses_dropped > 20
    assert board.joiner.stats.incomplete == 0  # a dropped pose is dropped whole
    s = board.joiner.stats.poses
    assert s == len(board.can_poses) and s + c.poses_dropped <= c.poses_scheduled


def test_interrupt_priorities_are_the_documented_ones() -> None:
    board = Board({"bias_time_ms": 0, "encoder_mode": 0})
    for irq, prio in IRQ_PRIORITIES.items():
        assert board.mcu.nvic.priority(irq) == prio, irq
    order = [Irq.EXTI0, Irq.USART1, Irq.USART2, Irq.TIM6_DAC, Irq.CAN1_RX0, Irq.FLASH]
    prios = [IRQ_PRIORITIES[i] for i in order]
    assert prios == sorted(prios) and IRQ_PRIORITIES[Irq.PENDSV] == 15


def test_the_tick_and_gyro_handlers_cost_what_is_declared() -> None:
    board = Board({"bias_time_ms": 0, "encoder_mode": 0, "integration": 2, "pose_point": 1})
    board.run_ms(20)
    before = board.mcu.stats().irqs
    board.run_ms(100)
    after = board.mcu.stats().irqs
    t = device_costs.TICK
    tick = (
        t.entry
        + t.latch_exti
        + costs.step_cost(2, True).cycles
        + t.status
        + t.enc_faults
        + t.room_check
        + t.pose_frame
        + device_costs.TX.kick
        + t.clear_latched
    )
    n = after["TIM6_DAC"].count - before["TIM6_DAC"].count
    body = after["TIM6_DAC"].body_cycles - before["TIM6_DAC"].body_cycles
    housekeeping = n // 50 * t.housekeeping  # two watchdog pends in 100 ticks
    assert n == 100 and body == n * tick + housekeeping
    c = costs
    frame = (  # a whole frame in one chunk: taken in one piece (the C core's short cut)
        c.CHUNK_BASE.cycles
        + c.CHUNK_FRAME.cycles
        + c.FRAME_CHECK.cycles
        + c.FRAME_ACCEPT.cycles
        + c.GYRO_DELTA.cycles
    )
    # Every frame's 36 bytes go through the parser once, whichever interrupt drained them.
    n_idle = after["USART1"].count - before["USART1"].count
    n_dma = after["DMA2_STREAM2"].count - before["DMA2_STREAM2"].count
    body = sum(after[k].body_cycles - before[k].body_cycles for k in ("USART1", "DMA2_STREAM2"))
    g = device_costs.GYRO
    assert n_idle == 100 and 5 <= n_dma <= 9  # a half of the 1024-byte ring per 14 frames
    whole = 100 * (frame - c.CHUNK_BASE.cycles) + n_idle * (g.idle + c.CHUNK_BASE.cycles)
    whole += n_dma * (g.dma + c.CHUNK_BASE.cycles)
    # a ring-half interrupt that splits a frame sends its two parts through the byte path
    split = 4 * (c.CHUNK_CALL.cycles + c.RX_HUNT.cycles) - c.CHUNK_FRAME.cycles
    split += 32 * (c.CHUNK_CALL.cycles + c.RX_COLLECT.cycles)
    assert whole <= body <= whole + n_dma * split
    load = board.mcu.stats().cpu_load
    assert 0.01 < load < 0.04  # ~3 % of 168 MHz at 1 kHz: tick (2.4 %) + gyro + stream


def test_the_device_rounds_every_can_velocity_tie_up_and_clamps_at_the_field() -> None:
    """PROTOCOL.md §1: half up, then clamped to int16 (VALUE_CLAMPED beyond the limits)."""
    ties = [1000 * k + 500 for k in range(-11, 11)]  # 22 exact .5 mm/s values, both signs
    for um in ties:
        expected = int((Fraction(um, 1000) + Fraction(1, 2)) // 1)
        assert mm_from_um(um) == expected
    assert mm_from_um(MM_CLAMP_HI_UM - 1) == 32767 == mm_from_um(MM_CLAMP_HI_UM)
    assert mm_from_um(MM_CLAMP_LO_UM) == -32768 == mm_from_um(MM_CLAMP_LO_UM - 10**6)
    assert mm_from_um(MM_CLAMP_LO_UM + 1) == -32768  # -32768.4995 rounds to the limit itself
