"""Transmit DMA flag events kept out of the heap while their interrupt is off change nothing:
flags, EN and NDTR read at any cycle, the bytes, the event count and the trace are those of
the same run with every flag event in the heap."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from firmware_model.mcu import (
    CR1_TE,
    CR1_UE,
    CR3_DMAT,
    FLAG_HTIF,
    FLAG_TCIF,
    Irq,
    Mcu,
    McuConfig,
    McuHalted,
)


def _run(seed: int, *, toggle: bool, cut: int | None) -> dict[str, Any]:
    """A tick that reads the TX stream and starts transfers; ``toggle``: HTIE/TCIE switched at
    random (events move between aside and the heap), else both always on. The DMA vector is
    disabled in the NVIC, so its requests pend but never run."""
    rng = np.random.Generator(np.random.PCG64(seed))
    mcu = Mcu(McuConfig(trace=True))
    u2 = mcu.usart2
    dma = u2.tx_dma
    u2.set_baud(921_600)
    u2.cr1 = CR1_UE | CR1_TE
    u2.cr3 = CR3_DMAT
    mcu.nvic.set_handler(Irq.DMA1_STREAM6, lambda: 1, 5, enable=False)
    if not toggle:
        dma.configure_interrupts(half=True, complete=True)
    seen: list[tuple[Any, ...]] = []
    plan = rng.integers(0, 1 << 30, (4000, 6)).tolist()
    k = [0]

    def look(tag: str) -> None:
        seen.append((tag, mcu.now, dma.enabled, dma.flags, dma.ndtr))

    def on_tick() -> int:
        mcu.tim6.sr = 0
        p = plan[k[0] % 4000]
        k[0] += 1
        look("tick")
        if p[0] % 3 == 0:
            if toggle:
                dma.configure_interrupts(half=bool(p[1] & 1), complete=bool(p[1] & 2))
            look("ie")
        if p[2] % 4 == 0:
            dma.clear_flags(FLAG_HTIF | FLAG_TCIF)
        data = bytes(range(1 + p[3] % 40))

        def start() -> None:
            u2.start_tx_dma(data)
            probe(dma.tx_writes)

        if not dma.enabled:
            if p[4] & 1:
                mcu.cpu.at_end(start)
            else:
                start()
        mcu.cpu.after(p[5] % 300, lambda: look("after"))
        return 300

    level = [0]
    last = [0]

    def probe(writes: list[int]) -> None:
        """An EXTI5 handler that reads the stream one cycle before, at or after each flag
        event (an edge at c - 12 starts its handler at c)."""
        n = len(writes)
        cycles = []
        for c in sorted({writes[n - n // 2 - 1], writes[-1]}):
            cycles.append(c - 12 + int(rng.integers(-1, 2)))
        cycles = sorted(c for c in set(cycles) if c > max(mcu.now, last[0]) + 40)
        if cycles:
            last[0] = cycles[-1]
        levels = []
        for _ in cycles:
            level[0] ^= 1
            levels.append(level[0])
        mcu.gpio.schedule_edges(cycles, [5] * len(cycles), levels)

    def on_probe() -> int:
        mcu.exti.pr = 1 << 5
        look("probe")
        return 1

    mcu.exti.configure(1 << 5)
    mcu.nvic.set_handler(Irq.EXTI9_5, on_probe, 0)

    mcu.tim6.configure(psc=0, arr=int(rng.integers(9_000, 30_000)))
    mcu.tim6.dier = 1
    mcu.nvic.set_handler(Irq.TIM6_DAC, on_tick, 2)
    mcu.tim6.start()
    if cut is not None:
        mcu.power_cut(cut)
    tx = []
    try:
        for end in range(250_000, 2_500_001, 250_000):
            mcu.run_until(end)
            tx.append(u2.drain_tx())
            seen.append(("run", mcu.now, dma.enabled, dma.flags, dma.ndtr))
    except McuHalted:
        pass
    st = mcu.stats()
    trace = [r for r in mcu.trace if not (r[1] == 0 and r[2] == Irq.DMA1_STREAM6)]
    return {
        "seen": seen,
        "tx": [(c.tolist(), d) for c, d in tx],
        "events": st.events,
        "trace": trace,
        "busy": st.busy_cycles,
        "halt": (mcu.halted, mcu.halt_cycle),
        "flag_events": [c for c, kind, a in mcu.trace if kind == 0 and a == Irq.DMA1_STREAM6],
    }


@pytest.mark.parametrize("seed", range(5))
def test_flag_events_aside_or_in_the_heap_give_the_same_run(seed: int) -> None:
    aside = _run(seed, toggle=True, cut=None)
    heap = _run(seed, toggle=False, cut=None)
    for key in ("seen", "tx", "events", "trace", "busy"):
        assert aside[key] == heap[key], key
    assert any(s[0] == "after" and s[3] for s in aside["seen"])  # flags seen mid-transfer
    probes = [s for s in aside["seen"] if s[0] == "probe"]
    assert len(probes) > 60 and len({s[3] for s in probes}) > 1  # flags change at the probes


def test_a_power_cut_at_a_flag_event_cycle() -> None:
    heap = _run(3, toggle=False, cut=None)
    # Cut exactly at the cycles where flag events raise the (disabled) DMA request.
    for cut in sorted({c for c in heap["flag_events"]})[:6]:
        a = _run(3, toggle=True, cut=cut)
        b = _run(3, toggle=False, cut=cut)
        for key in ("seen", "tx", "events", "trace", "busy", "halt"):
            assert a[key] == b[key], (cut, key)
        assert a["halt"] == ("power cut", cut)
