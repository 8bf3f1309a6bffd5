"""Cortex-M4 exception timing: priorities, preemption, tail-chaining, late arrival."""

from __future__ import annotations

import pytest
from mcu_fixtures import Sources

from firmware_model.mcu import (
    ENTRY_CYCLES,
    EXIT_CYCLES,
    TAIL_CHAIN_CYCLES,
    CostTable,
    HandlerError,
    Irq,
    Mcu,
    McuConfig,
    McuError,
    TraceKind,
    assert_span,
    expect_cycles,
    handler_spans,
)


def make(fast: bool = False) -> tuple[Mcu, Sources]:
    mcu = Mcu(McuConfig(trace=True, fast=fast))
    return mcu, Sources(mcu)


def test_documented_latencies_are_the_cortex_m4_figures() -> None:
    assert (ENTRY_CYCLES, EXIT_CYCLES, TAIL_CHAIN_CYCLES) == (12, 10, 6)


def test_single_interrupt_from_sleep_takes_entry_body_exit() -> None:
    mcu = Mcu(McuConfig(trace=True))
    mcu.nvic.set_handler(Irq.PENDSV, lambda: 40, priority=15)
    mcu.run_until(1000)
    mcu.nvic.set_pending(Irq.PENDSV)
    with expect_cycles(mcu, 12 + 40 + 10):
        mcu.run_until_idle()
    assert_span(mcu.trace, Irq.PENDSV, 0, 1012, 1052)
    st = mcu.stats().irqs["PENDSV"]
    assert (st.count, st.latency_min, st.latency_max, st.body_cycles) == (1, 12, 12, 40)
    assert st.overhead_cycles == 22


def test_expect_cycles_fails_on_a_wrong_count() -> None:
    mcu = Mcu()
    mcu.nvic.set_handler(Irq.PENDSV, lambda: 40, priority=15)
    mcu.nvic.set_pending(Irq.PENDSV)
    with pytest.raises(AssertionError, match="took 62 cycles"), expect_cycles(mcu, 61):
        mcu.run_until_idle()


def test_simultaneous_requests_run_in_priority_order_then_tail_chain() -> None:
    mcu, src = make()
    low = src.add(0, priority=5, cost=100)
    high = src.add(1, priority=2, cost=50)
    src.request(0, 1000)
    src.request(1, 1000)
    src.commit()
    mcu.run_until(2000)
    assert handler_spans(mcu.trace, high) == [(1012, 1062)]
    # The lower one tail-chains: 6 cycles after the higher one's body ends.
    assert handler_spans(mcu.trace, low) == [(1068, 1168)]
    sleeps = [c for c, k, _ in mcu.trace if k == TraceKind.SLEEP]
    assert sleeps == [1178]
    stats = mcu.stats()
    assert stats.irqs["EXTI0"].latency_max == 68
    assert stats.busy_cycles == 178


def test_equal_priority_goes_by_exception_number_and_never_preempts() -> None:
    mcu, src = make()
    a = src.add(3, priority=4, cost=80)
    b = src.add(1, priority=4, cost=80)
    src.request(3, 500)
    src.request(1, 500)
    src.request(3, 560)  # arrives while EXTI1 runs: same priority, waits
    src.commit()
    mcu.run_until(2000)
    assert handler_spans(mcu.trace, b) == [(512, 592)]
    assert handler_spans(mcu.trace, a) == [(598, 678)]
    assert not any(k == TraceKind.PREEMPT for _, k, _ in mcu.trace)


def test_higher_priority_preempts_and_the_lower_resumes() -> None:
    mcu, src = make()
    low = src.add(0, priority=6, cost=200)
    high = src.add(2, priority=1, cost=30)
    src.request(0, 1000)  # low starts at 1012, body would end at 1212
    src.request(2, 1100)  # preempts at 1100 after 88 body cycles of low
    src.commit()
    mcu.run_until(3000)
    assert handler_spans(mcu.trace, high) == [(1112, 1142)]
    # Exit of the high one (10 cycles) then low resumes with 112 body cycles left.
    assert handler_spans(mcu.trace, low) == [(1012, 1152 + 112)]
    kinds = [(c, k) for c, k, _ in mcu.trace if k in (TraceKind.PREEMPT, TraceKind.RESUME)]
    assert kinds == [(1100, TraceKind.PREEMPT), (1152, TraceKind.RESUME)]
    st = mcu.stats()
    assert st.busy_cycles == (1264 + 10) - 1000
    assert st.irqs["EXTI2"].latency_max == 12


def test_late_arrival_takes_over_the_entry() -> None:
    mcu, src = make()
    low = src.add(0, priority=6, cost=50)
    high = src.add(1, priority=1, cost=20)
    src.request(0, 1000)  # entry to low would complete at 1012
    src.request(1, 1004)  # late arrival: starts at max(1012, 1004 + 6)
    src.commit()
    mcu.run_until(2000)
    assert handler_spans(mcu.trace, high) == [(1012, 1032)]
    assert handler_spans(mcu.trace, low) == [(1038, 1088)]


def test_late_arrival_near_the_end_of_the_entry_costs_a_vector_fetch() -> None:
    mcu, src = make()
    low = src.add(0, priority=6, cost=50)
    high = src.add(1, priority=1, cost=20)
    src.request(0, 1000)
    src.request(1, 1010)  # two cycles before the entry ends: 1010 + 6
    src.commit()
    mcu.run_until(2000)
    assert handler_spans(mcu.trace, high) == [(1016, 1036)]
    assert handler_spans(mcu.trace, low) == [(1042, 1092)]


def test_request_during_exit_pop_preempts() -> None:
    mcu, src = make()
    first = src.add(0, priority=3, cost=40)
    second = src.add(1, priority=3, cost=40)
    src.request(0, 1000)  # body 1012..1052, exit would end at 1062
    src.request(1, 1056)  # during the exit: starts 6 cycles later
    src.commit()
    mcu.run_until(2000)
    assert handler_spans(mcu.trace, first) == [(1012, 1052)]
    assert handler_spans(mcu.trace, second) == [(1062, 1102)]
    st = mcu.stats()
    assert st.irqs["EXTI0"].overhead_cycles == 12 + 4
    assert st.irqs["EXTI1"].latency_max == 6


def test_request_right_after_the_exit_pays_a_full_entry() -> None:
    mcu, src = make()
    src.add(0, priority=3, cost=40)
    second = src.add(1, priority=3, cost=40)
    src.request(0, 1000)
    src.request(1, 1062)  # the exit ended at 1062: the CPU sleeps first
    src.commit()
    mcu.run_until(2000)
    assert handler_spans(mcu.trace, second) == [(1074, 1114)]


def test_request_at_the_body_end_tail_chains() -> None:
    mcu, src = make()
    src.add(0, priority=3, cost=40)
    second = src.add(1, priority=3, cost=40)
    src.request(0, 1000)
    src.request(1, 1052)
    src.commit()
    mcu.run_until(2000)
    assert handler_spans(mcu.trace, second) == [(1058, 1098)]


def test_basepri_and_primask_hold_interrupts_back() -> None:
    mcu, src = make()
    masked = src.add(1, priority=4, cost=30)
    unmasked = src.add(2, priority=1, cost=30)

    def mask() -> None:
        mcu.cpu.basepri = 4  # priority 4 and lower are held back
        mcu.cpu.after(100, lambda: setattr(mcu.cpu, "basepri", 0))

    owner = src.add(0, priority=8, cost=150, action=mask)
    src.request(0, 1000)  # starts at 1012, unmasks at 1112
    src.request(1, 1020)
    src.request(2, 1030)
    src.commit()
    mcu.run_until(3000)
    assert handler_spans(mcu.trace, unmasked) == [(1042, 1072)]
    # Held back until BASEPRI drops at body cycle 100 of the owner: 18 body cycles ran
    # before the preemption at 1030, the rest 82 after it resumed at 1030 + 12 + 30 + 10.
    unmask = 1082 + 82
    assert handler_spans(mcu.trace, masked) == [(unmask + 12, unmask + 42)]
    assert handler_spans(mcu.trace, owner)[0][0] == 1012


def test_primask_masks_everything_until_cleared() -> None:
    mcu = Mcu(McuConfig(trace=True))
    mcu.nvic.set_handler(Irq.PENDSV, lambda: 10, priority=0)
    mcu.cpu.primask = True
    mcu.nvic.set_pending(Irq.PENDSV)
    mcu.run_until(500)
    assert mcu.nvic.is_pending(Irq.PENDSV)
    mcu.cpu.primask = False
    mcu.run_until(1000)
    assert handler_spans(mcu.trace, Irq.PENDSV) == [(512, 522)]


def test_deferred_write_happens_at_its_body_cycle_even_when_preempted() -> None:
    mcu, src = make()
    seen: list[int] = []

    def action() -> None:
        mcu.cpu.after(50, lambda: seen.append(mcu.now))
        mcu.cpu.at_end(lambda: seen.append(mcu.now))

    src.add(0, priority=6, cost=100, action=action)
    src.add(1, priority=1, cost=30)
    src.request(0, 1000)  # body from 1012
    src.request(1, 1032)  # preempts after 20 body cycles, low resumes at 1032+12+30+10
    src.commit()
    mcu.run_until(3000)
    resume = 1032 + 12 + 30 + 10
    assert seen == [resume + 30, resume + 80]


def test_a_flag_not_cleared_retriggers_the_handler_forever() -> None:
    mcu = Mcu(McuConfig(trace=True))
    mcu.tim6.configure(psc=0, arr=999)  # 2000 cycles
    mcu.tim6.dier = 1
    mcu.nvic.set_handler(Irq.TIM6_DAC, lambda: 100, priority=3)  # forgets to clear UIF
    mcu.tim6.start()
    mcu.run_until(2000 + 12 + 100 + 6 + 100 + 1)
    spans = handler_spans(mcu.trace, Irq.TIM6_DAC)
    assert spans == [(2012, 2112), (2118, 2218)]


def test_handler_cost_contract_is_enforced() -> None:
    mcu = Mcu()
    mcu.nvic.set_handler(Irq.PENDSV, lambda: 0, priority=1)
    mcu.nvic.set_pending(Irq.PENDSV)
    with pytest.raises(HandlerError, match="at least 1"):
        mcu.run_until(100)
    mcu = Mcu()
    mcu.nvic.set_handler(Irq.PENDSV, lambda: 1.5, priority=1)  # type: ignore[arg-type,return-value]
    mcu.nvic.set_pending(Irq.PENDSV)
    with pytest.raises(HandlerError, match="cycle cost"):
        mcu.run_until(100)


def test_enabled_interrupt_without_handler_is_an_error() -> None:
    mcu = Mcu()
    mcu.nvic.enable(Irq.TIM2)
    mcu.nvic.set_pending(Irq.TIM2)
    with pytest.raises(HandlerError, match="no handler"):
        mcu.run_until(100)


def test_disabled_interrupt_stays_pending() -> None:
    mcu = Mcu(McuConfig(trace=True))
    mcu.nvic.set_handler(Irq.TIM3, lambda: 5, priority=2, enable=False)
    mcu.nvic.set_pending(Irq.TIM3)
    mcu.run_until(100)
    assert mcu.nvic.is_pending(Irq.TIM3)
    mcu.nvic.enable(Irq.TIM3)
    mcu.run_until(200)
    assert handler_spans(mcu.trace, Irq.TIM3) == [(112, 117)]


def test_cpu_load_is_busy_over_total() -> None:
    mcu = Mcu()
    costs = CostTable("tick", step=(1000, "test"))
    mcu.tim6.configure(psc=0, arr=9999)  # every 20 000 cycles

    def tick() -> int:
        mcu.tim6.sr = 0
        return costs.step

    mcu.tim6.dier = 1
    mcu.nvic.set_handler(Irq.TIM6_DAC, tick, priority=1)
    mcu.tim6.start()
    mcu.run_until(200_000 + 1022 + 1)
    st = mcu.stats()
    assert st.irqs["TIM6_DAC"].count == 10
    assert st.busy_cycles == 10 * (12 + 1000 + 10)
    assert st.cpu_load == pytest.approx(10 * 1022 / 201_023)


def test_software_pending_from_a_handler_runs_after_it() -> None:
    mcu = Mcu(McuConfig(trace=True))
    mcu.nvic.set_handler(Irq.PENDSV, lambda: 500, priority=15)

    def tick() -> int:
        mcu.tim6.sr = 0
        mcu.nvic.set_pending(Irq.PENDSV)  # background work at the lowest priority
        return 100

    mcu.tim6.configure(psc=0, arr=999)
    mcu.tim6.dier = 1
    mcu.nvic.set_handler(Irq.TIM6_DAC, tick, priority=1)
    mcu.tim6.start()
    mcu.run_until(3000)
    assert handler_spans(mcu.trace, Irq.TIM6_DAC) == [(2012, 2112)]
    assert handler_spans(mcu.trace, Irq.PENDSV) == [(2118, 2618)]


def test_run_until_idle_gives_up_on_a_handler_that_never_ends() -> None:
    mcu = Mcu()
    mcu.tim6.configure(psc=0, arr=99)
    mcu.tim6.dier = 1
    mcu.nvic.set_handler(Irq.TIM6_DAC, lambda: 50, priority=1)  # never clears UIF
    mcu.tim6.start()
    mcu.run_until(201)
    with pytest.raises(McuError, match="still busy"):
        mcu.run_until_idle(limit=10_000)
    assert mcu.now == 10_000


def test_run_until_idle_returns_at_once_when_nothing_can_run() -> None:
    mcu = Mcu()
    mcu.nvic.set_handler(Irq.TIM3, lambda: 5, priority=2, enable=False)
    mcu.nvic.set_pending(Irq.TIM3)
    assert mcu.run_until_idle() == 0


def test_interrupt_cleared_during_its_entry_is_not_taken() -> None:
    mcu = Mcu(McuConfig(trace=True))
    mcu.nvic.set_handler(Irq.TIM3, lambda: 5, priority=2)
    mcu.nvic.set_pending(Irq.TIM3)
    mcu.run_until(6)  # in the middle of the 12-cycle entry
    mcu.nvic.clear_pending(Irq.TIM3)
    mcu.run_until(100)
    assert handler_spans(mcu.trace, Irq.TIM3) == []
    assert mcu.stats().busy_cycles == 12 + 10
