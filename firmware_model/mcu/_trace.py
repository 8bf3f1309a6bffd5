"""Trace records of the CPU and NVIC: ``(cycle, kind, arg)`` tuples.

``arg`` is the CMSIS IRQ number for every kind except :attr:`TraceKind.LOST` (the EXTI line)
and :attr:`TraceKind.SLEEP` / :attr:`TraceKind.HALT` (0). Within one cycle, records appear in
the order the model processed them: the CPU transition of that cycle first, then inputs.
"""

from __future__ import annotations

from enum import IntEnum

TraceRecord = tuple[int, int, int]


class TraceKind(IntEnum):
    """What a trace record reports."""

    PEND = 0  #: an interrupt's pending bit was set (arg: IRQ)
    LOST = 1  #: an EXTI edge arrived while its line's pending bit was set (arg: line)
    START = 2  #: a handler started: its callable ran (arg: IRQ)
    END = 3  #: a handler's body completed (arg: IRQ)
    PREEMPT = 4  #: a running handler was preempted (arg: the preempted IRQ)
    RESUME = 5  #: a preempted handler resumed after the exit of the preempting one (arg: IRQ)
    SLEEP = 6  #: the CPU returned to thread mode and sleeps in WFI
    HALT = 7  #: the MCU stopped (power cut or watchdog reset)


def format_trace(records: list[TraceRecord]) -> str:
    """Human-readable trace, one record per line."""
    from firmware_model.mcu._irq import irq_name

    out = []
    for cycle, kind, arg in records:
        k = TraceKind(kind)
        if k in (TraceKind.SLEEP, TraceKind.HALT):
            what = ""
        elif k == TraceKind.LOST:
            what = f"line {arg}"
        else:
            what = irq_name(arg)
        out.append(f"{cycle:>14} {k.name:<8} {what}")
    return "\n".join(out)
