"""Incremental stepping: windows joined equal one run; determinism; commands between windows."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.world import World, WorldChunk, WorldError

MS = 168_000


def assert_same(a: WorldChunk, b: WorldChunk) -> None:
    for name in WorldChunk.array_fields():
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        assert np.array_equal(x, y), name
    assert a.end == b.end
    assert (a.start_cycle, a.end_cycle) == (b.start_cycle, b.end_cycle)


@pytest.mark.parametrize("profile", ["paper", "harsh"])
def test_random_windows_join_to_the_same_run_bit_for_bit(profile):
    big = World("square", profile, seed=3).run(duration_s=9.0)
    w = World("square", profile, seed=3)
    rng = np.random.default_rng(1)
    chunks = []
    while w.cycle < big.end_cycle:
        step = int(rng.choice([0, 1, 7, 1000, MS, 3 * MS + 17, 40 * MS, 700 * MS]))
        chunks.append(w.advance(min(big.end_cycle, w.cycle + step)))
    assert_same(big, WorldChunk.concatenate(chunks))


def test_chunk_content_is_sorted_with_line_tie_order():
    c = World("full-rate", "harsh", seed=1).run(duration_s=4.0)
    key = c.edge_cycle * 4 + c.edge_line
    assert np.all(np.diff(key) > 0)
    assert np.all(np.diff(c.gyro_cycle) > 0)
    assert np.all(np.diff(c.truth_cycle) == 16_800)  # every 100 us
    assert c.edge_cycle.dtype == np.int64 and c.edge_line.dtype == np.uint8
    assert c.gyro_cycle.dtype == np.int64 and c.gyro_value.dtype == np.uint8


def _drive(windows_ms: list[int]) -> WorldChunk:
    """Closed-loop style: change the command at 200 ms, 700 ms, 1200 ms; windows vary."""
    w = World("idle", "paper", seed=9)
    plan = {200: (0.8, 0.1, 0.5), 700: (-0.3, 0.6, -1.0), 1200: (0.0, 0.0, 0.0)}
    chunks, t = [], 0
    for step in windows_ms:
        nxt = t + step
        for at, cmd in plan.items():
            if t < at <= nxt:
                chunks.append(w.advance(at * MS))
                w.command(*cmd)
        chunks.append(w.advance(nxt * MS))
        t = nxt
    return WorldChunk.concatenate(chunks)


def test_commands_between_windows_are_window_independent():
    a = _drive([1] * 2000)
    b = _drive([250, 3, 997, 500, 250])
    assert_same(a, b)
    # The base really moved and stopped.
    assert a.end.travel_x_m != 0.0
    assert abs(np.diff(a.truth_x_c_m[-100:])).max() < 1e-9


def test_release_resumes_the_scenario_and_refuses_a_velocity_jump():
    w = World("straight-x", "ideal", seed=0)
    w.advance(1000 * MS)  # still in the settle pause
    w.command(0.0, 0.3, 0.0)
    w.advance(1500 * MS)
    with pytest.raises(WorldError):
        w.release()  # moving at 0.3 m/s, scenario at rest
    w.command(0.0, 0.0, 0.0)
    w.advance(3000 * MS)
    w.release()
    c = w.advance(w.end_cycle + 2000 * MS)
    # The scenario's 5 m line ran from where the base was left.
    assert c.end.travel_x_m == pytest.approx(5.0, abs=1e-9)
    assert c.end.y_c_m == pytest.approx(c.truth_y_c_m[0], abs=1e-12)


def test_same_seed_same_run_other_seed_other_run():
    a = World("paper-line-0.8", "paper", seed=5).run(duration_s=5.0)
    b = World("paper-line-0.8", "paper", seed=5).run(duration_s=5.0)
    c = World("paper-line-0.8", "paper", seed=6).run(duration_s=5.0)
    assert_same(a, b)
    assert not np.array_equal(a.gyro_value, c.gyro_value)


def test_advance_refuses_going_back():
    w = World("idle", "ideal")
    w.advance(10 * MS)
    with pytest.raises(ValueError):
        w.advance(5 * MS)
    with pytest.raises(ValueError):
        w.command(float("nan"), 0.0, 0.0)
    with pytest.raises(ValueError):
        w.command(9.0, 0.0, 0.0)


def test_commands_at_unaligned_cycles_with_speculation_and_faults():
    """Commands and gyro faults at arbitrary cycles; the windows between them differ."""
    rng = np.random.default_rng(4)
    events = sorted(int(c) for c in rng.integers(1, 1500 * MS, 12))
    cmds = [tuple(rng.uniform(-0.5, 0.5, 3)) for _ in events]

    def drive(split_seed: int) -> WorldChunk:
        w = World("square", "harsh", seed=2)
        r = np.random.default_rng(split_seed)
        chunks = []
        for i, (at, cmd) in enumerate(zip(events, cmds, strict=True)):
            while w.cycle < at:
                chunks.append(w.advance(min(at, w.cycle + int(r.integers(1, 30 * MS)))))
            if i % 3 == 2:
                w.inject_gyro_fault("crc", 2)
            if i % 4 == 3:
                try:
                    w.release()  # refused when the base still moves: the same in both runs
                except WorldError:
                    w.command(0.0, 0.0, 0.0)
            else:
                w.command(*cmd)
        chunks.append(w.advance(2000 * MS))
        return WorldChunk.concatenate(chunks)

    a, b = drive(1), drive(2)
    assert_same(a, b)
    assert np.count_nonzero(a.frame_fault) >= 8


@pytest.mark.parametrize("profile", ["paper", "harsh"])
def test_gyro_bytes_rendered_ahead_are_taken_back_by_faults_and_commands(profile):
    """1 ms windows (the world computes ahead, and renders the frames of a quiet gyro ahead of
    the hand-out) against one window from event to event: every fault kind, a stuck sequence
    right after frames rendered ahead, and commands that recompute the frames."""
    events = [
        (30 * MS, "stuck", 2), (31 * MS, "crc", 1), (95 * MS + 5, "drop", 2),
        (140 * MS, "command", 0), (150 * MS + 7, "stuck", 3), (260 * MS, "stop", 0),
        (300 * MS, "resume", 0), (420 * MS + 1, "status", 2), (500 * MS, "release", 0),
    ]  # fmt: skip

    def drive(window: int | None) -> WorldChunk:
        w = World("square", profile, seed=5)
        chunks = []
        for at, kind, count in events:
            while w.cycle < at:
                chunks.append(w.advance(at if window is None else min(at, w.cycle + window)))
            if kind == "command":
                w.command(0.2, 0.0, 0.3)
            elif kind == "release":
                w.command(0.0, 0.0, 0.0)
            else:
                w.inject_gyro_fault(kind, count)
        chunks.append(w.advance(700 * MS))
        return WorldChunk.concatenate(chunks)

    fine, coarse = drive(MS), drive(None)
    assert_same(fine, coarse)
    assert np.count_nonzero(fine.frame_fault) >= 40  # the stop alone silences 40 frames
