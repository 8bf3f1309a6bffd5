"""Cycle-timing assertions for tests."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

from firmware_model.mcu._trace import TraceKind, TraceRecord

if TYPE_CHECKING:
    from firmware_model.mcu._mcu import Mcu


@contextmanager
def expect_cycles(mcu: Mcu, cycles: int) -> Iterator[None]:
    """Assert that the block advances ``mcu.now`` by exactly ``cycles``.

    Example::

        mcu.nvic.set_pending(Irq.PENDSV)
        with expect_cycles(mcu, 12 + 40 + 10):
            mcu.run_until_idle()
    """
    start = mcu.now
    yield
    took = mcu.now - start
    if took != cycles:
        raise AssertionError(
            f"block took {took} cycles (cycle {start} to {mcu.now}), expected {cycles}"
        )


def handler_spans(trace: list[TraceRecord], irq: int) -> list[tuple[int, int]]:
    """(start, end) cycles of each completed run of ``irq``'s handler, from a trace."""
    spans = []
    open_starts: list[int] = []
    for cycle, kind, arg in trace:
        if arg != irq:
            continue
        if kind == TraceKind.START:
            open_starts.append(cycle)
        elif kind == TraceKind.END:
            spans.append((open_starts.pop(), cycle))
    return spans


def assert_span(trace: list[TraceRecord], irq: int, index: int, start: int, end: int) -> None:
    """Assert that run ``index`` of ``irq``'s handler started and ended at the given cycles."""
    spans = handler_spans(trace, irq)
    if index >= len(spans):
        raise AssertionError(f"IRQ {irq} ran {len(spans)} times, no run {index}")
    got = spans[index]
    if got != (start, end):
        raise AssertionError(f"IRQ {irq} run {index}: cycles {got}, expected {(start, end)}")
