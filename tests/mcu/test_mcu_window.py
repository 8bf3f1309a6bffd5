"""The fast path across whole windows equals the scalar kernel: edges served inside the
bodies of lower-priority handlers (stretching them), heap events run between edges, deferred
writes that read or change the decoder, halts, both batch forms (per pass and by prefix)."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcu_fixtures import decoder_mcu, quadrature_edges

from firmware_model.mcu import (
    CR1_IDLEIE,
    CR1_RE,
    CR1_TE,
    CR1_UE,
    CR3_DMAR,
    CR3_DMAT,
    IER_FMPIE0,
    RF0R_RFOM0,
    CanFrame,
    Irq,
    McuHalted,
)


def _board(
    seed: int,
    *,
    fast: bool,
    prefix: bool,
    exti_prio: int = 2,
    tick_prio: int = 3,
    can_prio: int = 1,
    gap: int = 900,
    jitter: int = 880,
    n_edges: int = 4000,
    windows: int = 9,
    cut: bool = False,
) -> dict[str, Any]:
    rng = np.random.Generator(np.random.PCG64(seed))
    mcu, dec = decoder_mcu(fast=fast, prefix=prefix, priorities=(exti_prio,) * 4)
    assert mcu.exti.batch_path is not None
    mcu.exti.batch_path.min_edges = 1
    u1, u2, can = mcu.usart1, mcu.usart2, mcu.can1
    u1.set_baud(921_600)
    u2.set_baud(921_600)
    rx = bytearray(72)
    u1.cr3 = CR3_DMAR
    u1.rx_dma.start_rx(rx)
    u1.cr1 = CR1_UE | CR1_RE | CR1_IDLEIE
    u2.cr1 = CR1_UE | CR1_TE
    u2.cr3 = CR3_DMAT
    can.set_bitrate(1_000_000)
    can.accept_all()
    can.ier = IER_FMPIE0
    seen: list[tuple[Any, ...]] = []
    offsets = rng.integers(1, 1500, 64).tolist()

    def look(tag: str) -> None:
        seen.append((tag, mcu.now, tuple(dec.count), tuple(dec.state), tuple(dec.errors)))

    def on_tick() -> int:
        mcu.tim6.sr = 0
        look("tick")
        k = len(seen)
        mcu.cpu.after(offsets[k % 64], lambda: look("after"))
        if k % 5 == 0:
            # A deferred write that changes the decoder (a firmware resetting its counter).
            def reset() -> None:
                dec.count[0] = 0
                look("reset")

            mcu.cpu.after(offsets[(k + 7) % 64], reset)
        frame = bytes([k % 256, *(c & 0xFF for c in dec.count)])
        mcu.cpu.at_end(lambda: u2.start_tx_dma(frame))
        if k % 3 == 0:
            mcu.nvic.set_pending(Irq.PENDSV)
        return 1500 + offsets[(k + 3) % 64]

    def on_idle() -> int:
        u1.sr  # noqa: B018 - SR then DR read clears IDLE
        u1.dr  # noqa: B018
        look("idle")
        return 400

    def on_can_rx() -> int:  # above the EXTI priority: the fast path must step aside
        can.read_fifo0()
        can.rf0r = RF0R_RFOM0
        look("can")
        return 300

    def background() -> int:
        look("pendsv")
        return 4000

    mcu.tim6.configure(psc=0, arr=int(rng.integers(20_000, 40_000)))
    mcu.tim6.dier = 1
    mcu.nvic.set_handler(Irq.TIM6_DAC, on_tick, tick_prio)
    mcu.nvic.set_handler(Irq.USART1, on_idle, 4)
    mcu.nvic.set_handler(Irq.CAN1_RX0, on_can_rx, can_prio)
    mcu.nvic.set_handler(Irq.PENDSV, background, 15)
    mcu.tim6.start()
    cyc, lines, levels = quadrature_edges(rng, n_edges, gap, jitter)
    end = int(cyc[-1]) + 3000
    char = u1.char_cycles
    starts = 5000 + np.arange(end // 60_000) * 60_000
    bcyc = (starts[:, None] + char * np.arange(1, 13)[None, :]).ravel()
    bval = rng.integers(0, 256, bcyc.size)
    for k in range(1, 6):
        can.inject(k * end // 6 + int(rng.integers(0, 1000)), CanFrame(0x600, bytes([k])))
    if cut:
        mcu.power_cut(int(rng.integers(end // 3, 2 * end // 3)))
    bounds = np.unique(np.concatenate(([0, end], rng.integers(1, end, windows - 1))))
    tx: list[tuple[int, bytes]] = []
    for a, b in itertools.pairwise(bounds.tolist()):
        i, j = np.searchsorted(cyc, [a, b])
        mcu.gpio.schedule_edges(cyc[i:j], lines[i:j], levels[i:j])
        i, j = np.searchsorted(bcyc, [a + char if a else 0, b + char])
        u1.schedule_rx(bcyc[i:j], bval[i:j])
        try:
            mcu.run_until(b)
        except McuHalted:
            break
        c, d = u2.drain_tx()
        tx.append((int(c.sum()), d))
        if mcu.halted is not None:
            break
    stats = mcu.stats()
    return {
        "trace": list(mcu.trace),
        "log": list(dec.log or []),
        "dec": (dec.state, dec.count, dec.errors),
        "seen": seen,
        "tx": tx,
        "irqs": stats.irqs,
        "busy": stats.busy_cycles,
        "lost": stats.lost_edges,
        "requests": stats.exti_requests,
        "events": stats.events,
        "halt": (mcu.halted, mcu.halt_cycle),
        "fast_edges": stats.fast_path_edges,
    }


def _same(a: dict[str, Any], b: dict[str, Any]) -> None:
    for key in a:
        if key != "fast_edges":
            assert a[key] == b[key], key


@pytest.mark.parametrize("prefix", [False, True])
@pytest.mark.parametrize("seed", range(3))
def test_edges_inside_lower_priority_bodies_equal_the_scalar_kernel(
    seed: int, prefix: bool
) -> None:
    scalar = _board(seed, fast=False, prefix=prefix)
    fast = _board(seed, fast=True, prefix=prefix)
    _same(scalar, fast)
    assert fast["fast_edges"] > 3000  # most edges went the fast way
    kinds = {s[0] for s in fast["seen"]}
    assert {"tick", "after", "reset", "idle", "can", "pendsv"} <= kinds
    # The tick's body was preempted by edges the fast path served (PREEMPT of TIM6).
    assert any(k == 4 and arg == Irq.TIM6_DAC for _c, k, arg in fast["trace"])


@pytest.mark.parametrize("prefix", [False, True])
def test_dense_edges_with_lost_ones_and_clusters(prefix: bool) -> None:
    scalar = _board(5, fast=False, prefix=prefix, gap=60, jitter=59, n_edges=5000, windows=4)
    fast = _board(5, fast=True, prefix=prefix, gap=60, jitter=59, n_edges=5000, windows=4)
    _same(scalar, fast)
    assert sum(fast["lost"]) > 0


@pytest.mark.parametrize("prefix", [False, True])
def test_a_power_cut_in_the_middle_of_a_window(prefix: bool) -> None:
    scalar = _board(8, fast=False, prefix=prefix, cut=True, windows=3)
    fast = _board(8, fast=True, prefix=prefix, cut=True, windows=3)
    _same(scalar, fast)
    assert fast["halt"][0] == "power cut"


def test_a_lower_handler_above_the_edges_keeps_the_scalar_kernel_exact() -> None:
    # The tick has a higher priority than the edges: inside it the fast path must not serve.
    scalar = _board(2, fast=False, prefix=True, exti_prio=4, tick_prio=2)
    fast = _board(2, fast=True, prefix=True, exti_prio=4, tick_prio=2)
    _same(scalar, fast)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    prefix=st.booleans(),
    gap=st.integers(30, 2000),
    tick_prio=st.sampled_from([0, 3, 5]),
    windows=st.integers(1, 12),
)
def test_random_boards_equal_the_scalar_kernel(
    seed: int, prefix: bool, gap: int, tick_prio: int, windows: int
) -> None:
    kw = {"prefix": prefix, "gap": gap, "jitter": gap - 1, "n_edges": 600, "windows": windows}
    scalar = _board(seed, fast=False, tick_prio=tick_prio, **kw)  # type: ignore[arg-type]
    fast = _board(seed, fast=True, tick_prio=tick_prio, **kw)  # type: ignore[arg-type]
    _same(scalar, fast)


@settings(max_examples=150, deadline=None)
@given(
    gaps=st.lists(st.integers(0, 70), min_size=2, max_size=40),
    lines=st.lists(st.integers(0, 3), min_size=40, max_size=40),
    line_costs=st.lists(st.integers(1, 60), min_size=4, max_size=4),
)
def test_the_plan_schedule_equals_the_kernel(
    gaps: list[int], lines: list[int], line_costs: list[int]
) -> None:
    """The plan's schedule (closed-form pairs, replayed clusters) against the scalar kernel:
    handler starts, lost edges and the cycles the CPU goes back to sleep."""
    from firmware_model.mcu import Mcu, McuConfig, TraceKind
    from firmware_model.mcu._schedule import schedule_one_level

    n = len(gaps)
    r = 100 + np.cumsum(np.array(gaps, np.int64))
    ln = np.array(lines[:n], np.int64)
    cost = np.array(line_costs, np.int64)[ln]
    s = schedule_one_level(r, ln + Irq.EXTI0 + 16, cost)
    lost = s.lost if s.lost is not None else np.zeros(n, bool)

    mcu = Mcu(McuConfig(trace=True, fast=False))
    mcu.exti.configure(0b1111)
    for line in range(4):

        def handler(line: int = line) -> int:
            mcu.exti.pr = 1 << line
            return line_costs[line]

        mcu.nvic.set_handler(Irq.EXTI0 + line, handler, 1)
    level = [0, 0, 0, 0]
    lv = []
    for x in ln.tolist():
        level[x] ^= 1
        lv.append(level[x])
    mcu.gpio.schedule_edges(r, ln, np.array(lv))
    mcu.run_until(int(r[-1]) + 400)
    tr = mcu.trace
    starts = sorted(c for c, k, _a in tr if k == TraceKind.START)
    sleeps = [c for c, k, _a in tr if k == TraceKind.SLEEP]
    assert sorted(s.start[~lost].tolist()) == starts
    lost_edges = sorted(zip(r[lost].tolist(), ln[lost].tolist(), strict=True))
    assert lost_edges == sorted((c, a) for c, k, a in tr if k == TraceKind.LOST)
    assert sorted(set(s.period_end.tolist())) == sleeps


@pytest.mark.parametrize("window", [1, 2, 5])
def test_a_cluster_replay_longer_than_its_window_is_replayed_again(
    window: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Clusters are replayed over a window of the requests; a busy period that runs past it is
    replayed over a longer one: the schedule is the one a window of every request gives."""
    from firmware_model.mcu import _schedule

    rng = np.random.default_rng(window)
    n = 3000
    r = 100 + np.cumsum(rng.integers(0, 40, n)).astype(np.int64)  # dense: long clusters
    exc = rng.integers(0, 4, n).astype(np.int64) + Irq.EXTI0 + 16
    cost = rng.integers(1, 60, n).astype(np.int64)
    whole = _schedule.schedule_one_level(r, exc, cost)
    monkeypatch.setattr(_schedule, "REPLAY_WINDOW", window)
    short = _schedule.schedule_one_level(r, exc, cost)
    assert whole.lost is not None and short.lost is not None
    assert int(np.diff(np.flatnonzero(np.diff(whole.period_end))).max()) > window  # long ones
    for name in ("start", "lost", "ovh_in", "ovh_out", "period_end", "clustered_edges"):
        assert np.array_equal(getattr(whole, name), getattr(short, name)), name
