"""Flash pages: unlock, program/erase timing from DS8626, and power cuts mid-operation."""

from __future__ import annotations

import pytest

from firmware_model.mcu import (
    KEY1,
    KEY2,
    SR_BSY,
    SR_EOP,
    SR_PGAERR,
    SR_PGSERR,
    SR_WRPERR,
    FlashLayout,
    Irq,
    Mcu,
    McuConfig,
    McuHalted,
    handler_spans,
)

BASE = 0x0800_4000
PROGRAM = 16 * 168  # 16 us at 168 MHz
ERASE = 250 * 168_000  # 250 ms at 168 MHz


def unlocked(config: McuConfig | None = None, image: bytes | None = None) -> Mcu:
    mcu = Mcu(config, flash_image=image)
    mcu.flash.keyr = KEY1
    mcu.flash.keyr = KEY2
    assert not mcu.flash.locked
    return mcu


def test_datasheet_timings_in_cycles() -> None:
    mcu = Mcu()
    assert (mcu.flash.program_cycles, mcu.flash.erase_cycles) == (PROGRAM, ERASE)
    worst = Mcu(McuConfig(flash=FlashLayout(timing="max")))
    assert (worst.flash.program_cycles, worst.flash.erase_cycles) == (100 * 168, 500 * 168_000)


def test_locked_flash_refuses_and_a_wrong_key_locks_it_out() -> None:
    mcu = Mcu()
    assert not mcu.flash.program_word(BASE, 0)
    assert mcu.flash.sr & SR_WRPERR
    mcu.flash.keyr = 0x1234
    mcu.flash.keyr = KEY1
    mcu.flash.keyr = KEY2
    assert mcu.flash.locked
    assert mcu.stats().flash_errors == 1


def test_program_is_busy_for_the_program_time_and_clears_bits_only() -> None:
    mcu = unlocked(McuConfig(trace=True))
    mcu.flash.eopie = True

    def on_flash() -> int:
        mcu.flash.sr = SR_EOP  # rc_w1
        return 25

    mcu.nvic.set_handler(Irq.FLASH, on_flash, 6)
    mcu.run_until(100)
    assert mcu.flash.program_word(BASE + 8, 0x1234_5678)
    assert mcu.flash.sr & SR_BSY
    assert not mcu.flash.program_word(BASE + 12, 0)  # busy: sequence error, ignored
    assert mcu.flash.sr & SR_PGSERR
    mcu.run_until(100 + PROGRAM)
    assert mcu.flash.sr & SR_BSY
    mcu.run_until(100 + PROGRAM + 1)
    assert not mcu.flash.sr & SR_BSY
    assert mcu.flash.read_word(BASE + 8) == 0x1234_5678
    assert mcu.flash.read_word(BASE + 12) == 0xFFFF_FFFF
    mcu.run_until(100 + PROGRAM + 100)
    assert handler_spans(mcu.trace, Irq.FLASH) == [(100 + PROGRAM + 12, 100 + PROGRAM + 37)]
    assert mcu.flash.program_word(BASE + 8, 0xFFFF_0000)  # can only clear bits
    mcu.run_until(mcu.now + PROGRAM + 1)
    assert mcu.flash.read_word(BASE + 8) == 0x1234_0000


def test_eop_needs_eopie_and_misaligned_is_an_alignment_error() -> None:
    mcu = unlocked()
    mcu.flash.program_word(BASE, 1)
    mcu.run_until(PROGRAM + 1)
    assert not mcu.flash.sr & SR_EOP
    assert not mcu.flash.program_word(BASE + 2, 1)
    assert mcu.flash.sr & SR_PGAERR
    with pytest.raises(ValueError):
        mcu.flash.program_word(0x0800_0000, 1)


def expected_partial_program(old: int, new: int, elapsed: int, total: int) -> int:
    """Docs: of the bits the program clears, the lowest floor(k * f) are cleared."""
    clearing = [b for b in range(32) if (old >> b) & 1 and not (new >> b) & 1]
    done = len(clearing) * elapsed // total
    value = old
    for b in clearing[:done]:
        value &= ~(1 << b)
    return value


@pytest.mark.parametrize("elapsed", [0, 1, PROGRAM // 3, PROGRAM // 2, PROGRAM - 1])
def test_power_cut_during_program_leaves_the_documented_partial_word(elapsed: int) -> None:
    mcu = unlocked()
    new = 0x0F0F_1234
    mcu.run_until(1000)
    mcu.flash.program_word(BASE + 64, new)
    mcu.power_cut(1000 + elapsed)
    mcu.run_until(1000 + 10 * PROGRAM)
    assert mcu.halted == "power cut" and mcu.halt_cycle == 1000 + elapsed
    word = mcu.flash.read_word(BASE + 64)
    assert word == expected_partial_program(0xFFFF_FFFF, new, elapsed, PROGRAM)
    if 0 < elapsed < PROGRAM and elapsed >= PROGRAM // 3:
        assert word not in (0xFFFF_FFFF, new)  # really partial
    with pytest.raises(McuHalted):
        mcu.run_until(10**9)
    restarted = Mcu(flash_image=mcu.flash.image())
    assert restarted.flash.read_word(BASE + 64) == word
    assert restarted.halted is None


def test_power_cut_during_erase_erases_a_prefix_of_the_page() -> None:
    mcu = unlocked()
    words = 16 * 1024 // 4
    for i in range(words):
        mcu.flash._write_word(1, i, i)  # fill page 1 directly (test set-up)
    mcu.flash.erase_page(1)
    cut = ERASE * 3 // 10
    mcu.power_cut(cut)
    mcu.run_until(ERASE)
    done = words * cut // ERASE
    base1 = 0x0800_8000
    assert mcu.flash.read_word(base1 + 4 * (done - 1)) == 0xFFFF_FFFF
    assert mcu.flash.read_word(base1 + 4 * done) == done
    assert mcu.flash.read_word(base1 + 4 * (words - 1)) == words - 1
    assert mcu.flash.read(BASE, 4) == b"\xff" * 4  # the other page is untouched


def test_power_cut_while_idle_just_halts() -> None:
    mcu = Mcu()
    mcu.power_cut(500)
    assert mcu.run_until(1000) == 500
    assert mcu.halted == "power cut"


def test_image_round_trip_and_size_check() -> None:
    mcu = unlocked()
    mcu.flash.program_word(BASE + 4, 0xDEAD_BEEF)
    mcu.run_until(PROGRAM + 1)
    image = mcu.flash.image()
    assert len(image) == 2 * 16 * 1024
    assert Mcu(flash_image=image).flash.read_word(BASE + 4) == 0xDEAD_BEEF
    with pytest.raises(ValueError):
        Mcu(flash_image=image[:-1])
