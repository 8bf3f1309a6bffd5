"""General-purpose timer in encoder mode (TIM2/TIM3), with the exact digital input filter.

Nothing here raises an interrupt: the counter is evaluated lazily. Edges are pushed by the
GPIO port when the world schedules them; the digital filter and the x4 counting are applied
to them with numpy at that point, and a read of ``CNT`` at cycle ``t`` looks up the count of
the filtered transitions before ``t``.

Filter model (RM0090, TIMx_CCMR1 ICxF, "fSAMPLING" and "N"): the input is sampled every
``P`` CPU cycles at cycles ``k * P`` (the timer clock is synchronous to HCLK, phase 0); a
sample at cycle ``c`` sees the edges of cycles before ``c``. The filtered output changes to a
level after ``N`` consecutive samples at that level, at the cycle of the ``N``-th sample. A
pulse with fewer than ``N`` samples inside it is rejected. ``ICxF = 0`` (no filter) is
``N = 1`` at the timer clock: the resynchroniser, which misses pulses between two samples.

Counting (RM0090, "Counting direction versus encoder signals"): SMS = 1 counts on TI2 edges
only, 2 on TI1 edges only, 3 on both (x4); the direction of each edge depends on the level
of the other filtered input. ``CCxP`` inverts an input. Both filtered outputs changing on the
same sample are applied TI1 first. The counter counts modulo ``ARR + 1``.

A configuration change while enabled restarts the input filter from the current input levels
(the filtered outputs keep their values; a differing input then needs ``N`` samples).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from firmware_model.mcu._core import Core
from firmware_model.mcu._gpio import Gpio

#: ICxF -> (sampling period in timer-clock cycles, with CKD = 1; N samples). RM0090 TIMx_CCMR1.
#: Entries of fDTS/k scale with the clock division CKD (fDTS = fCK_INT / CKD).
FILTER_TABLE: Final[dict[int, tuple[int, int, bool]]] = {
    # icf: (divider, N, divider applies to fDTS rather than fCK_INT)
    0: (1, 1, False),
    1: (1, 2, False),
    2: (1, 4, False),
    3: (1, 8, False),
    4: (2, 6, True),
    5: (2, 8, True),
    6: (4, 6, True),
    7: (4, 8, True),
    8: (8, 6, True),
    9: (8, 8, True),
    10: (16, 5, True),
    11: (16, 6, True),
    12: (16, 8, True),
    13: (32, 5, True),
    14: (32, 6, True),
    15: (32, 8, True),
}


def _direction_table(mode: int) -> NDArray[np.int64]:
    """Count delta indexed by ``prev_state * 4 + new_state``; state = TI1 | TI2 << 1."""
    table = np.zeros(16, np.int64)
    for prev in range(4):
        for new in range(4):
            changed = prev ^ new
            if changed == 1 and mode in (2, 3):  # TI1 edge
                rising = bool(new & 1)
                other = bool(new & 2)
                table[prev * 4 + new] = 1 if rising != other else -1
            elif changed == 2 and mode in (1, 3):  # TI2 edge
                rising = bool(new & 2)
                other = bool(new & 1)
                table[prev * 4 + new] = 1 if rising == other else -1
    return table


_DIRECTION: Final = {mode: _direction_table(mode) for mode in (1, 2, 3)}


@dataclass
class FilterState:
    """State of one channel's digital filter between two chunks of edges.

    Attributes:
        out: filtered output level (0/1) after every emitted transition.
        level: input level of the open (last) run of samples.
        start: sample index of the first sample of the open run.
        prev_start: first sample of the run before it, which the open run's samples would
            rejoin if the open run turns out to hold no sample (a glitch between two
            samples split across two chunks); equal to ``start`` when that cannot happen.
    """

    out: int
    level: int
    start: int
    prev_start: int


def filter_edges(
    state: FilterState,
    cycles: NDArray[np.int64],
    levels: NDArray[np.int64],
    period: int,
    n: int,
    horizon: int,
) -> NDArray[np.int64]:
    """Run one channel's filter over new real edges (levels alternate, start != state.level).

    Returns the cycles of the filtered transitions that are final (each toggles the output);
    ``state`` is updated.
    A transition of the open run is final when its cycle is at most ``horizon`` (no edge can
    come before it any more); later ones stay tentative (see :func:`tentative`).
    """
    a = cycles // period + 1  # first sample that sees each edge
    if a.size and a[0] - state.start >= n and (a.size == 1 or int(np.diff(a).min()) >= n):
        # Fast path: no pulse shorter than the filter. Every run qualifies N - 1 samples
        # after it starts; the last, open one only if that is before the horizon.
        last_final = (int(a[-1]) + n - 1) * period <= horizon
        k = a.size if last_final else a.size - 1
        out = (a[:k] + (n - 1)) * period
        if state.level != state.out:
            out = np.concatenate(([(state.start + n - 1) * period], out))
        if k:
            state.out = int(levels[k - 1])
        elif state.level != state.out:
            state.out = state.level
        can_vanish = int(a[-1]) * period > horizon
        before_last = int(a[-2]) if a.size >= 2 else state.start
        state.level = int(levels[-1])
        state.start = int(a[-1])
        state.prev_start = before_last if can_vanish else state.start
        return out
    big = np.int64(1) << 62
    if state.prev_start < state.start:
        head_s = [state.prev_start, state.start]
        head_l = [1 - state.level, state.level]
    else:
        head_s = [state.start]
        head_l = [state.level]
    starts = np.concatenate((head_s, a))
    lv = np.concatenate((head_l, levels))
    ends = np.concatenate((starts[1:], [big]))
    keep = starts < ends
    starts, lv = starts[keep], lv[keep]
    first = np.concatenate(([True], lv[1:] != lv[:-1]))
    rs, rl = starts[first], lv[first]
    re = np.concatenate((rs[1:], [big]))
    qual = (re - rs) >= n
    qs = rs[qual] + (n - 1)
    ql = rl[qual]
    final = qs * period <= horizon
    qs, ql = qs[final], ql[final]
    prev = np.concatenate(([state.out], ql[:-1]))
    change = ql != prev
    out_cyc = qs[change] * period
    if ql.size:
        state.out = int(ql[-1])
    state.level = int(rl[-1])
    state.start = int(rs[-1])
    # The open run can only turn out empty if its first sample lies after the horizon (a later
    # edge may then come before that sample); only then is the run before it still needed.
    can_vanish = rs.size >= 2 and int(rs[-1]) * period > horizon
    state.prev_start = int(rs[-2]) if can_vanish else state.start
    return out_cyc


def tentative(state: FilterState, period: int, n: int) -> int:
    """Cycle at which the open run would change the output (-1 if it would not)."""
    if state.level == state.out:
        return -1
    return (state.start + n - 1) * period


class EncoderTimer:
    """A general-purpose timer used as a quadrature encoder counter.

    Args:
        core: the MCU core.
        gpio: the input port.
        name: "TIM2", "TIM3", ...
        pins: (CH1 pin, CH2 pin) of the board wiring.
        counter_bits: 32 for TIM2/TIM5, 16 for the others (STM32F4).
        timer_div: CPU cycles per timer-clock cycle (fCK_INT).
    """

    def __init__(
        self,
        core: Core,
        gpio: Gpio,
        name: str,
        pins: tuple[int, int],
        counter_bits: int,
        timer_div: int,
    ) -> None:
        self._core = core
        self._gpio = gpio
        self.name = name
        self.pins = pins
        self.counter_bits = counter_bits
        self._timer_div = timer_div
        self._arr = (1 << counter_bits) - 1
        self._sms = 0
        self._icf = (0, 0)
        self._ckd = 1
        self._pol = (0, 0)
        self._enabled = False
        self._started = False
        # Final filtered transitions (both channels merged in time order): cycle, net count
        # after it, filtered state (TI1 | TI2 << 1, polarity applied) after it.
        self._tr_cyc: NDArray[np.int64] = np.zeros(0, np.int64)
        self._tr_cum: NDArray[np.int64] = np.zeros(0, np.int64)
        self._tr_state: NDArray[np.int64] = np.zeros(0, np.int64)
        self._count_base = 0  # count before the first stored transition
        self._state_base = 0  # state before the first stored transition
        self._count_last = 0  # count after the last stored transition
        self._state_last = 0  # state after the last stored transition
        self._cnt_ref = 0  # CNT value at the reference point
        self._count_ref = 0  # net count at the reference point
        self._filters = [FilterState(0, 0, 0, 0), FilterState(0, 0, 0, 0)]
        self._pn = [(timer_div, 1), (timer_div, 1)]
        # The state before each batch of edges not reached yet, with the batch, so that the
        # edges from a cycle on can be withdrawn exactly (:meth:`_retract`).
        self._batches: list[tuple[tuple[object, ...], NDArray[np.int64], NDArray[np.uint8],
                                  NDArray[np.uint8]]] = []  # fmt: skip
        gpio.connect(pins, self._on_edges, self._retract)

    # ------------------------------------------------------------ configuration
    def configure_encoder(
        self,
        *,
        sms: int = 3,
        ic1f: int = 0,
        ic2f: int = 0,
        cc1p: bool = False,
        cc2p: bool = False,
        ckd: int = 1,
        arr: int | None = None,
    ) -> None:
        """Set SMCR.SMS, CCMR1.IC1F/IC2F, CCER.CC1P/CC2P, CR1.CKD and ARR.

        Args:
            sms: 1 (TI2 edges), 2 (TI1 edges) or 3 (both: x4).
            ic1f, ic2f: input filter settings 0..15 (see :data:`FILTER_TABLE`).
            cc1p, cc2p: invert TI1 / TI2.
            ckd: clock division 1, 2 or 4 (fDTS = fCK_INT / ckd).
            arr: auto-reload value; the counter counts modulo ``arr + 1``.
        """
        if sms not in (1, 2, 3):
            raise ValueError(f"{self.name} SMS: expected 1, 2 or 3 (encoder modes), got {sms!r}")
        for nm, f in (("IC1F", ic1f), ("IC2F", ic2f)):
            if f not in FILTER_TABLE:
                raise ValueError(f"{self.name} IC{nm}: expected 0..15, got {f!r}")
        if ckd not in (1, 2, 4):
            raise ValueError(f"{self.name} CKD: expected 1, 2 or 4, got {ckd!r}")
        if arr is not None and not 0 < arr < 1 << self.counter_bits:
            raise ValueError(
                f"{self.name} ARR: expected 1..{(1 << self.counter_bits) - 1}, got {arr!r}"
            )
        self._rebase()
        if arr is not None:
            self._arr = arr
        self._sms = sms
        self._icf = (ic1f, ic2f)
        self._ckd = ckd
        self._pol = (int(cc1p), int(cc2p))
        if self._enabled:
            self._restart()

    def filter_setting(self, channel: int) -> tuple[int, int]:
        """(sampling period in CPU cycles, N) of channel 1 or 2's filter."""
        div, n, dts = FILTER_TABLE[self._icf[channel - 1]]
        return self._timer_div * div * (self._ckd if dts else 1), n

    def enable(self) -> None:
        """CR1.CEN = 1: start counting; the filtered inputs start at the current levels."""
        if self._sms == 0:
            raise ValueError(f"{self.name}: configure_encoder() before enable()")
        if self._enabled:
            return
        self._rebase()
        self._enabled = True
        self._restart()

    def disable(self) -> None:
        """CR1.CEN = 0: the counter holds its value."""
        self._rebase()
        self._enabled = False
        self._drop_from(self._core.now)
        self._batches.clear()  # a withdrawal never goes back past this

    @property
    def enabled(self) -> bool:
        """CR1.CEN."""
        return self._enabled

    @property
    def arr(self) -> int:
        """TIMx_ARR: the counter counts modulo ``arr + 1``."""
        return self._arr

    @property
    def cnt(self) -> int:
        """TIMx_CNT at the current cycle (filtered transitions of earlier cycles)."""
        return (self._cnt_ref + self._count(self._core.now) - self._count_ref) % (self._arr + 1)

    @cnt.setter
    def cnt(self, value: int) -> None:
        if not 0 <= value < 1 << self.counter_bits:
            raise ValueError(f"{self.name} CNT: expected a {self.counter_bits}-bit value")
        self._count_ref = self._count(self._core.now)
        self._cnt_ref = value

    @property
    def counts(self) -> int:
        """Net counts since cycle 0, unwrapped (a test and statistics aid, not a register)."""
        return self._count(self._core.now)

    # ---------------------------------------------------------------- internals
    def _rebase(self) -> None:
        self._cnt_ref = self.cnt
        self._count_ref = self._count(self._core.now)

    def _count(self, t: int) -> int:
        """Net count of filtered transitions at cycles before ``t``."""
        self._finalise_before(t)
        k = int(np.searchsorted(self._tr_cyc, t, "left"))
        return int(self._tr_cum[k - 1]) if k > 0 else self._count_base

    def _finalise_before(self, t: int) -> None:
        """Make tentative transitions before ``t`` final: every edge before ``t`` is known."""
        if not self._enabled:
            return
        while True:
            best = -1
            best_ch = -1
            for ch in (0, 1):
                p, n = self._pn[ch]
                c = tentative(self._filters[ch], p, n)
                if 0 <= c < t and (best < 0 or c < best):
                    best, best_ch = c, ch
            if best < 0:
                return
            f = self._filters[best_ch]
            f.out = f.level
            f.prev_start = f.start
            self._append(np.array([best], np.int64), np.array([best_ch], np.int64))

    def _on_edges(
        self, cycles: NDArray[np.int64], pins: NDArray[np.uint8], levels: NDArray[np.uint8]
    ) -> None:
        """New real edges of the port (only this timer's pins matter, and only if enabled)."""
        if not self._enabled:
            return
        p1, p2 = self.pins
        sel = (pins == p1) | (pins == p2)
        if not sel.any():
            return
        now = self._core.now
        self._trim(now)
        batches = self._batches
        while batches and batches[0][1][-1] < now:  # every edge of it reached: never withdrawn
            batches.pop(0)
        cycles, pins, levels = cycles[sel], pins[sel], levels[sel]
        batches.append((self._state(), cycles, pins, levels))
        self._process(cycles, (pins == p2).astype(np.int64), levels.astype(np.int64))

    def _state(self) -> tuple[object, ...]:
        """Everything processing a batch of edges changes (arrays are replaced, never
        changed in place, so references do)."""
        return (
            [FilterState(f.out, f.level, f.start, f.prev_start) for f in self._filters],
            self._tr_cyc, self._tr_cum, self._tr_state, self._count_base, self._state_base,
            self._count_last, self._state_last,
        )  # fmt: skip

    def _retract(self, t: int) -> None:
        """The port's edges at ``t`` or later are withdrawn (``t`` >= now): go back to the
        state before the first batch holding one and process that batch's earlier edges
        again, which is the state these edges alone would have given."""
        batches = self._batches
        j = 0
        while j < len(batches) and batches[j][1][-1] < t:
            j += 1
        if j == len(batches):
            return
        state, cycles, pins, levels = batches[j]
        del batches[j:]
        filters, *arrays = state
        self._filters = [FilterState(f.out, f.level, f.start, f.prev_start) for f in filters]  # type: ignore[attr-defined]
        (
            self._tr_cyc, self._tr_cum, self._tr_state, self._count_base, self._state_base,
            self._count_last, self._state_last,
        ) = arrays  # type: ignore[assignment]  # fmt: skip
        k = int(cycles.searchsorted(t, "left"))
        if k and self._enabled:
            self._on_edges(cycles[:k], pins[:k], levels[:k])

    def _process(
        self, cycles: NDArray[np.int64], ch: NDArray[np.int64], lvl: NDArray[np.int64]
    ) -> None:
        horizon = int(cycles[-1])
        parts_c = []
        parts_ch = []
        for c in (0, 1):
            # A channel without new edges still runs: its open run may qualify before the
            # horizon, and must then be stored in time order with the other channel's.
            sel = ch == c
            p, n = self._pn[c]
            out_c = filter_edges(
                self._filters[c], cycles[sel], lvl[sel] ^ self._pol[c], p, n, horizon
            )
            parts_c.append(out_c)
            parts_ch.append(np.full(out_c.size, c, np.int64))
        if not parts_c:
            return
        cyc = np.concatenate(parts_c)
        if cyc.size:
            chan = np.concatenate(parts_ch)
            order = np.lexsort((chan, cyc))
            self._append(cyc[order], chan[order])

    def _append(self, cyc: NDArray[np.int64], chan: NDArray[np.int64]) -> None:
        """Store final transitions (each toggles its channel's output) with their counts."""
        toggles = np.left_shift(np.int64(1), chan)
        states = np.bitwise_xor.accumulate(toggles) ^ self._state_last
        prev = np.concatenate(([self._state_last], states[:-1]))
        delta = _DIRECTION[self._sms][prev * 4 + states]
        cum = np.cumsum(delta) + self._count_last
        self._tr_cyc = np.concatenate((self._tr_cyc, cyc))
        self._tr_cum = np.concatenate((self._tr_cum, cum))
        self._tr_state = np.concatenate((self._tr_state, states))
        self._state_last = int(states[-1])
        self._count_last = int(cum[-1])

    def _trim(self, now: int) -> None:
        """Forget transitions before the last one before ``now`` (memory stays flat)."""
        k = int(np.searchsorted(self._tr_cyc, now, "left")) - 1
        if k > 0:
            self._count_base = int(self._tr_cum[k - 1])
            self._state_base = int(self._tr_state[k - 1])
            self._tr_cyc = self._tr_cyc[k:]
            self._tr_cum = self._tr_cum[k:]
            self._tr_state = self._tr_state[k:]

    def _drop_from(self, t: int) -> None:
        """Discard stored transitions at ``t`` or later (a reconfiguration at ``t``)."""
        self._finalise_before(t)
        k = int(np.searchsorted(self._tr_cyc, t, "left"))
        if k < self._tr_cyc.size:
            self._count_last = int(self._tr_cum[k - 1]) if k > 0 else self._count_base
            self._state_last = int(self._tr_state[k - 1]) if k > 0 else self._state_base
            self._tr_cyc = self._tr_cyc[:k]
            self._tr_cum = self._tr_cum[:k]
            self._tr_state = self._tr_state[:k]

    def _restart(self) -> None:
        """(Re)start the input filters at the current cycle from the current input levels."""
        now = self._core.now
        self._drop_from(now)
        self._pn = [self.filter_setting(1), self.filter_setting(2)]
        g = self._gpio
        idr = g.idr
        levels = [((idr >> pin) & 1) ^ pol for pin, pol in zip(self.pins, self._pol, strict=True)]
        if not self._started:
            # First start: the filtered outputs take the input levels without counting.
            self._started = True
            self._state_last = self._state_base = levels[0] | levels[1] << 1
        for c in (0, 1):
            out = (self._state_last >> c) & 1
            start = now // self._pn[c][0] + 1
            self._filters[c] = FilterState(out, levels[c], start, start)
        # Edges already scheduled for now or later: the GPIO port still holds them. A
        # withdrawal never goes back past this restart.
        self._batches.clear()
        k = int(np.searchsorted(g._cyc, now, "left"))
        self._on_edges(g._cyc[k:], g._line[k:], g._lvl[k:])
