"""GPIO input timeline and EXTI pending bits: lost edges, edge selection, IDR timing."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from mcu_fixtures import Sources

from firmware_model.mcu import Irq, Mcu, McuConfig, ScheduleError, TraceKind, handler_spans


def test_edge_while_pending_is_lost_and_counted() -> None:
    mcu = Mcu(McuConfig(trace=True))
    src = Sources(mcu)
    irq = src.add(0, priority=2, cost=40)
    src.request(0, 1000)  # pending from 1000, cleared when the handler starts at 1012
    src.request(0, 1005)  # lost
    src.request(0, 1011)  # lost
    src.request(0, 1012)  # arrives after the start cleared the bit: a new request
    src.commit()
    mcu.run_until(5000)
    assert mcu.exti.lost_edges[0] == 2
    assert mcu.exti.requests[0] == 2
    assert [(c, a) for c, k, a in mcu.trace if k == TraceKind.LOST] == [(1005, 0), (1011, 0)]
    assert handler_spans(mcu.trace, irq) == [(1012, 1052), (1058, 1098)]
    assert mcu.stats().lost_edges[0] == 2


def test_handler_reads_idr_as_it_starts() -> None:
    mcu = Mcu()
    seen: list[int] = []

    def handler() -> int:
        mcu.exti.pr = 1
        seen.append(mcu.gpio.idr)
        return 40

    mcu.exti.configure(0b1)
    mcu.nvic.set_handler(Irq.EXTI0, handler, 1)
    # Pin 0 rises at 100 (request), pin 5 (no EXTI) rises at 105 and 112, falls at 111.
    mcu.gpio.schedule_edges([100, 105, 111, 112], [0, 5, 5, 5], [1, 1, 0, 1])
    mcu.run_until(1000)
    # The handler starts at 112: it sees the edges of cycles < 112 only.
    assert seen == [0b1]


def test_edge_selection_and_mask() -> None:
    mcu = Mcu()
    mcu.exti.configure(0b01, rising=True, falling=False)
    mcu.exti.configure(0b10, rising=False, falling=True)
    runs = [0, 0]

    def make(line: int) -> Callable[[], int]:
        def h() -> int:
            mcu.exti.pr = 1 << line
            runs[line] += 1
            return 10

        return h

    mcu.nvic.set_handler(Irq.EXTI0, make(0), 1)
    mcu.nvic.set_handler(Irq.EXTI1, make(1), 1)
    cyc = np.arange(1, 9) * 1000
    mcu.gpio.schedule_edges(cyc, [0, 0, 0, 0, 1, 1, 1, 1], [1, 0, 1, 0, 1, 0, 1, 0])
    mcu.run_until(20_000)
    assert runs == [2, 2]  # rising edges of line 0, falling edges of line 1
    mcu.exti.imr = 0
    mcu.gpio.schedule_edges([21_000, 22_000], [0, 0], [1, 0])
    mcu.run_until(30_000)
    assert runs == [2, 2]
    assert mcu.exti.pr == 0


def test_repeated_level_is_not_an_edge() -> None:
    mcu = Mcu()
    mcu.gpio.schedule_edges([10, 20, 30], [3, 3, 3], [1, 1, 0])
    assert mcu.gpio.redundant_edges == 1
    assert mcu.gpio.edges_scheduled == 2
    mcu.run_until(25)
    assert mcu.gpio.idr == 0b1000
    mcu.run_until(31)
    assert mcu.gpio.idr == 0


def test_initial_levels() -> None:
    mcu = Mcu()
    mcu.gpio.set_levels(0b1010)
    assert mcu.gpio.idr == 0b1010
    mcu.gpio.schedule_edges([5], [1], [0])
    mcu.run_until(6)
    assert mcu.gpio.idr == 0b1000
    with pytest.raises(ScheduleError):
        mcu.gpio.set_levels(0)


@pytest.mark.parametrize(
    ("cycles", "lines", "levels"),
    [
        ([5, 3], [0, 0], [1, 0]),  # out of order
        ([1], [16], [1]),  # no such pin
        ([1], [0], [2]),  # not a level
        ([1, 2], [0], [1, 0]),  # shapes differ
    ],
)
def test_bad_edges_are_refused(cycles: list[int], lines: list[int], levels: list[int]) -> None:
    mcu = Mcu()
    with pytest.raises(ScheduleError):
        mcu.gpio.schedule_edges(cycles, lines, levels)


def test_edges_in_the_past_are_refused() -> None:
    mcu = Mcu()
    mcu.run_until(100)
    with pytest.raises(ScheduleError, match="past"):
        mcu.gpio.schedule_edges([99], [0], [1])
    mcu.gpio.schedule_edges([100], [0], [1])
    with pytest.raises(ScheduleError):
        mcu.gpio.schedule_edges([50], [1], [1])


def test_shared_vector_lines() -> None:
    mcu = Mcu()
    seen: list[int] = []

    def h() -> int:
        pr = mcu.exti.pr
        seen.append(pr)
        mcu.exti.pr = pr
        return 20

    mcu.exti.configure(0b11 << 5)
    mcu.nvic.set_handler(Irq.EXTI9_5, h, 1)
    mcu.gpio.schedule_edges([100, 101], [5, 6], [1, 1])
    mcu.run_until(1000)
    assert seen == [0b11 << 5]
