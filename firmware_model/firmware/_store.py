"""The configuration store: RAM copy, the loaded (saved) copy, and the interrupt-driven save.

Slots and their record are those of :mod:`._flashcfg` (two slots with magic, counter and CRC;
the magic programmed last). Slot ``i`` is the first ``SLOT_SIZE`` bytes of flash page ``i`` of
the MCU's layout (sectors 1 and 2 of an STM32F405/407 by default).

A save (``save_config``) is a small state machine driven by the FLASH end-of-operation
interrupt: unlock, erase the target sector, program the image word by word (the body first,
the magic word last), then read the slot back, decode it and compare it with what was meant
to be written; only then is the request acknowledged. While it runs, requests that change the
configuration get ``nack BUSY``. Any flash error flag, or a read-back that does not decode to
the saved values, ends the save with ``nack FLASH_ERROR``; the previous slot is untouched, so
the old configuration still loads at the next boot.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

from firmware_model.firmware._devcosts import FLASH
from firmware_model.firmware._errors import FirmwareError
from firmware_model.firmware._flashcfg import SLOT_SIZE, Loaded, decode_slot, load, plan_save
from firmware_model.mcu import KEY1, KEY2, SR_EOP, SR_PGAERR, SR_PGSERR, SR_WRPERR, Mcu

_ERRORS: Final = SR_WRPERR | SR_PGAERR | SR_PGSERR

#: Called when a save ends: (verified, save counter or 0).
SaveDone = Callable[[bool, int], None]


@dataclass
class StoreCounters:
    """What the store did since boot.

    Attributes:
        saves_ok: saves verified and acknowledged.
        saves_failed: saves ended with FLASH_ERROR.
        words_programmed: flash words programmed.
        erases: sector erases started.
    """

    saves_ok: int = 0
    saves_failed: int = 0
    words_programmed: int = 0
    erases: int = 0


class ConfigStore:
    """RAM configuration (raw values by parameter id), its saved copy and the flash save.

    Args:
        mcu: the MCU whose flash holds the slots.

    Attributes:
        ram: the configuration in RAM (every parameter, raw, by id).
        saved: the configuration in flash as loaded at boot or last saved.
        defaults: both slots were invalid at boot (CONFIG_DEFAULTS).
        loaded: what :func:`load` returned at boot.
        counters: :class:`StoreCounters`.
    """

    def __init__(self, mcu: Mcu) -> None:
        self._mcu = mcu
        self._flash = mcu.flash
        self.loaded: Loaded = load(self._read_slots())
        self.ram: dict[int, int] = dict(self.loaded.values)
        self.saved: dict[int, int] = dict(self.loaded.values)
        self.defaults = self.loaded.defaults
        self.counters = StoreCounters()
        self._words: list[tuple[int, int]] = []
        self._next = 0
        self._slot = -1
        self._counter = 0
        self._snapshot: dict[int, int] = {}
        self._done: SaveDone | None = None
        self._busy = False

    @property
    def busy(self) -> bool:
        """A save is running."""
        return self._busy

    @property
    def unsaved(self) -> bool:
        """The RAM configuration differs from the saved one (CONFIG_UNSAVED)."""
        return self.ram != self.saved

    def _read_slots(self) -> list[bytes]:
        return [self._flash.read(base, SLOT_SIZE) for base in self._flash.layout.bases[:2]]

    def start_save(self, done: SaveDone) -> bool:
        """Begin saving the RAM configuration; ``done`` is called when it ends.

        Returns:
            False if the save could not start (already busy, or the erase was refused, in
            which case ``done`` has been called with ``False``).
        """
        if self._busy:
            return False
        self._snapshot = dict(self.ram)
        try:
            plan = plan_save(self._read_slots(), self._snapshot)
        except (FirmwareError, ValueError):
            self.counters.saves_failed += 1
            done(False, 0)
            return False
        image = plan.image + b"\xff" * (-len(plan.image) % 4)
        base = self._flash.layout.bases[plan.slot]
        words: list[tuple[int, int]] = []
        for offset, data in plan.writes:
            data = image[offset : offset + len(data) + (-len(data) % 4)]
            for k in range(0, len(data), 4):
                words.append((base + offset + k, int.from_bytes(data[k : k + 4], "little")))
        self._words = words
        self._next = 0
        self._slot = plan.slot
        self._counter = plan.counter
        self._done = done
        flash = self._flash
        if flash.locked:
            flash.keyr = KEY1
            flash.keyr = KEY2
        flash.sr = _ERRORS | SR_EOP  # clear stale flags (rc_w1)
        flash.eopie = True
        self._busy = True
        self.counters.erases += 1
        if not flash.erase_page(plan.slot):
            self._finish(False)
        return True

    def on_flash_irq(self) -> int:
        """FLASH end-of-operation handler: next word, or the verification; returns cycles."""
        flash = self._flash
        sr = flash.sr
        flash.sr = SR_EOP | (sr & _ERRORS)
        if not self._busy:
            return int(FLASH.step)
        if sr & _ERRORS:
            self._finish(False)
            return int(FLASH.error)
        if self._next < len(self._words):
            address, word = self._words[self._next]
            self._next += 1
            self.counters.words_programmed += 1
            if not flash.program_word(address, word):
                self._finish(False)
                return int(FLASH.error)
            return int(FLASH.step)
        base = flash.layout.bases[self._slot]
        record = decode_slot(flash.read(base, SLOT_SIZE))
        ok = (
            record is not None
            and record.counter == self._counter
            and dict(record.values) == self._snapshot
        )
        self._finish(ok)
        return int(FLASH.step) + int(FLASH.verify)

    def _finish(self, ok: bool) -> None:
        flash = self._flash
        flash.eopie = False
        flash.lock()
        self._busy = False
        if ok:
            self.saved = dict(self._snapshot)
            self.counters.saves_ok += 1
        else:
            self.counters.saves_failed += 1
        done, self._done = self._done, None
        if done is not None:
            done(ok, self._counter if ok else 0)
