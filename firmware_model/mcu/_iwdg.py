"""Independent watchdog (IWDG), clocked by the LSI oscillator.

Registers modelled (RM0090 section 21): ``KR`` (0xCCCC start, 0xAAAA reload, 0x5555 unlocks
``PR`` and ``RLR``), ``PR`` (0..6: divide by 4 << PR) and ``RLR`` (12 bits). Once started it
cannot be stopped; ``(RLR + 1) * (4 << PR)`` LSI periods after the last reload the MCU is reset,
which halts the model (the rig restarts it). The LSI frequency is a configuration value
(STM32F405/407 datasheet DS8626: 17 to 47 kHz, 32 kHz typical); the timeout is rounded up to
a whole CPU cycle. The prescaler phase at a reload is not modelled.
"""

from __future__ import annotations

from fractions import Fraction
from typing import Final

from firmware_model.mcu._clock import round_fraction
from firmware_model.mcu._core import Core

KR_START: Final = 0xCCCC
KR_RELOAD: Final = 0xAAAA
KR_UNLOCK: Final = 0x5555


class Iwdg:
    """Independent watchdog."""

    def __init__(self, core: Core, lsi_hz: int) -> None:
        self._core = core
        self.lsi_hz = lsi_hz
        self._pr = 0
        self._rlr = 0xFFF
        self._unlocked = False
        self.running = False
        self._deadline = -1
        self._armed_at = -1
        #: Writes to PR/RLR without the 0x5555 unlock (ignored, as on silicon).
        self.ignored_writes = 0
        self.reloads = 0

    @property
    def timeout_cycles(self) -> int:
        """CPU cycles from a reload to the reset."""
        ticks = (self._rlr + 1) * (4 << self._pr)
        return round_fraction(Fraction(ticks * self._core.hclk_hz, self.lsi_hz), "ceil", "IWDG")

    @property
    def kr(self) -> int:
        """IWDG_KR is write-only (reads 0)."""
        return 0

    @kr.setter
    def kr(self, value: int) -> None:
        if value == KR_UNLOCK:
            self._unlocked = True
        elif value == KR_START:
            self.running = True
            self._reload()
        elif value == KR_RELOAD:
            self._unlocked = False
            if self.running:
                self.reloads += 1
                self._reload()

    @property
    def pr(self) -> int:
        """IWDG_PR: prescaler divider 4 << PR."""
        return self._pr

    @pr.setter
    def pr(self, value: int) -> None:
        if not 0 <= value <= 6:
            raise ValueError(f"IWDG PR: expected 0..6, got {value!r}")
        if self._unlocked:
            self._pr = value
        else:
            self.ignored_writes += 1

    @property
    def rlr(self) -> int:
        """IWDG_RLR: reload value 0..4095."""
        return self._rlr

    @rlr.setter
    def rlr(self, value: int) -> None:
        if not 0 <= value <= 0xFFF:
            raise ValueError(f"IWDG RLR: expected 0..4095, got {value!r}")
        if self._unlocked:
            self._rlr = value
        else:
            self.ignored_writes += 1

    def _reload(self) -> None:
        self._deadline = self._core.now + self.timeout_cycles
        if self._armed_at < 0 or self._armed_at > self._deadline:
            self._arm(self._deadline)

    def _arm(self, cycle: int) -> None:
        self._armed_at = cycle
        self._core.schedule(cycle, self._check)

    def _check(self, t: int) -> None:
        if t != self._armed_at:
            return
        self._armed_at = -1
        if t >= self._deadline:
            self._core.halt(t, "IWDG reset")
        else:
            self._arm(self._deadline)
