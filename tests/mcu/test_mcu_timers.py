"""TIM6 basic timer and the independent watchdog."""

from __future__ import annotations

import pytest

from firmware_model.mcu import KR_RELOAD, KR_START, KR_UNLOCK, Irq, Mcu, McuConfig, McuHalted


def test_tim6_update_period_and_counter() -> None:
    mcu = Mcu(McuConfig(trace=True))
    mcu.tim6.configure(psc=83, arr=999)  # 84 MHz / 84 / 1000 = 1 kHz
    assert mcu.tim6.period_cycles == 168_000
    starts = []

    def tick() -> int:
        starts.append(mcu.now)
        mcu.tim6.sr = 0
        return 300

    mcu.tim6.dier = 1
    mcu.nvic.set_handler(Irq.TIM6_DAC, tick, 1)
    mcu.run_until(1000)
    mcu.tim6.start()
    mcu.run_until(1000 + 42_000)
    assert mcu.tim6.cnt == 42_000 // 168  # counts at 1 MHz
    mcu.run_until(1000 + 5 * 168_000 + 13)
    assert starts == [1000 + k * 168_000 + 12 for k in range(1, 6)]
    assert mcu.tim6.missed_updates == 0


def test_tim6_update_found_uif_set_is_counted() -> None:
    mcu = Mcu()
    mcu.tim6.configure(psc=0, arr=99)
    mcu.tim6.start()  # no interrupt, nobody clears UIF
    mcu.run_until(200 * 10 + 1)
    assert mcu.tim6.updates == 10 and mcu.tim6.missed_updates == 9
    assert mcu.stats().timer_missed_updates["TIM6"] == 9


def test_tim6_new_period_applies_from_the_next_update() -> None:
    mcu = Mcu()
    mcu.tim6.configure(psc=0, arr=99)  # 200 cycles
    mcu.tim6.start()
    mcu.run_until(50)
    mcu.tim6.configure(psc=0, arr=199)  # 400 cycles, from the update at 200
    mcu.run_until(601)
    assert mcu.tim6.updates == 2  # at 200 and 600


def test_iwdg_resets_exactly_at_its_timeout_unless_reloaded() -> None:
    mcu = Mcu()
    mcu.iwdg.kr = KR_UNLOCK
    mcu.iwdg.pr = 0  # /4
    mcu.iwdg.rlr = 31  # 32 ticks of 4 LSI periods at 32 kHz = 4 ms
    timeout = 32 * 4 * 168_000_000 // 32_000
    assert mcu.iwdg.timeout_cycles == timeout
    mcu.iwdg.kr = KR_START
    for k in range(1, 6):
        mcu.run_until(k * (timeout - 100))
        mcu.iwdg.kr = KR_RELOAD
    assert mcu.halted is None
    last = mcu.now
    mcu.run_until(last + 2 * timeout)
    assert mcu.halted == "IWDG reset" and mcu.halt_cycle == last + timeout
    with pytest.raises(McuHalted):
        mcu.run_until(last + 3 * timeout)


def test_iwdg_registers_need_the_unlock_key() -> None:
    mcu = Mcu()
    mcu.iwdg.rlr = 5
    assert mcu.iwdg.rlr == 0xFFF and mcu.iwdg.ignored_writes == 1
    mcu.run_until(10**8)
    assert mcu.halted is None  # not started: no reset
