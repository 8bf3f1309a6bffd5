"""Basic timer (TIM6/TIM7): a prescaled up-counter with an update interrupt.

Registers modelled (RM0090 section 20): ``PSC``, ``ARR`` (both taking effect at the next
update event while counting: the prescaler is always buffered, ARR as with ARPE = 1),
``CR1.CEN``, ``DIER.UIE``, ``SR.UIF`` (rc_w0) and ``CNT`` (read). An update event happens
every ``timer_div * (PSC + 1) * (ARR + 1)`` CPU cycles after ``CEN`` is set; it sets ``UIF``
and, with ``UIE``, requests the interrupt. An update that finds ``UIF`` still set is counted
in :attr:`BasicTimer.missed_updates` (the firmware did not serve the previous tick in time).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

from firmware_model.mcu._core import Core

SR_UIF: Final = 0x1
DIER_UIE: Final = 0x1


class BasicTimer:
    """TIM6-style basic timer."""

    def __init__(self, core: Core, name: str, exc: int, timer_div: int) -> None:
        self._core = core
        self.name = name
        self._exc = exc
        self._timer_div = timer_div
        self._psc = 0
        self._arr = 0xFFFF
        self._next_psc = 0
        self._next_arr = 0xFFFF
        self._running = False
        self._t0 = 0  # cycle at which the counter last restarted from 0
        self._gen = 0
        self._uif = False
        self._uie = False
        #: Update events that found UIF still set.
        self.missed_updates = 0
        #: Update events so far.
        self.updates = 0

    def configure(self, psc: int, arr: int) -> None:
        """Write PSC and ARR (0..65535); while counting they apply from the next update."""
        for nm, v in (("PSC", psc), ("ARR", arr)):
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 0xFFFF:
                raise ValueError(f"{self.name} {nm}: expected 0..65535, got {v!r}")
        if arr == 0:
            raise ValueError(f"{self.name} ARR: 0 stops the counter; expected 1..65535")
        self._next_psc, self._next_arr = psc, arr
        if not self._running:
            self._psc, self._arr = psc, arr

    @property
    def period_cycles(self) -> int:
        """CPU cycles between two update events with the current PSC and ARR."""
        return self._timer_div * (self._psc + 1) * (self._arr + 1)

    def start(self) -> None:
        """CR1.CEN = 1: count from 0; the first update comes one period later."""
        if self._running:
            return
        self._running = True
        self._gen += 1
        self._t0 = self._core.now
        self._core.schedule(self._t0 + self.period_cycles, self._make_update(self._gen))

    def stop(self) -> None:
        """CR1.CEN = 0."""
        self._running = False
        self._gen += 1

    def _make_update(self, gen: int) -> Callable[[int], None]:
        def update(t: int) -> None:
            if gen != self._gen:
                return
            self.updates += 1
            if self._uif:
                self.missed_updates += 1
            self._uif = True
            self._psc, self._arr = self._next_psc, self._next_arr
            self._t0 = t
            self._core.schedule(t + self.period_cycles, update)
            if self._uie:
                self._core.set_level(self._exc, True, t)

        return update

    @property
    def cnt(self) -> int:
        """TIMx_CNT at the current cycle."""
        if not self._running:
            return 0
        return (self._core.now - self._t0) // (self._timer_div * (self._psc + 1))

    @property
    def sr(self) -> int:
        """TIMx_SR: UIF (bit 0)."""
        return SR_UIF if self._uif else 0

    @sr.setter
    def sr(self, value: int) -> None:
        # rc_w0: writing 0 clears, writing 1 leaves the bit as it is.
        if not value & SR_UIF and self._uif:
            self._uif = False
            self._core.set_level(self._exc, False, self._core.now)

    @property
    def dier(self) -> int:
        """TIMx_DIER: UIE (bit 0)."""
        return DIER_UIE if self._uie else 0

    @dier.setter
    def dier(self, value: int) -> None:
        self._uie = bool(value & DIER_UIE)
        self._core.set_level(self._exc, self._uie and self._uif, self._core.now)
