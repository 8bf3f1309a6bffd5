"""GPIO input port and EXTI edge interrupts.

The world drives the 16 input pins of one port with edges scheduled in bulk from numpy
arrays. Pin ``n`` is EXTI line ``n`` (SYSCFG_EXTICR selecting this port for every line).

Registers modelled (RM0090 sections 8 and 12):

- ``GPIOx_IDR`` (:attr:`Gpio.idr`): the pin levels at the current cycle; an edge at cycle
  ``c`` is visible from cycle ``c + 1`` on to a reader at cycle ``c`` (a handler that starts
  at ``c`` runs before the inputs of cycle ``c``);
- ``EXTI_IMR``, ``EXTI_RTSR``, ``EXTI_FTSR``: interrupt mask, rising and falling triggers;
- ``EXTI_PR``: pending bits, set by a selected edge on an unmasked line, cleared by writing 1
  (:attr:`Exti.pr`). An edge that arrives while its line's pending bit is set is lost: it is
  counted in :attr:`Exti.lost_edges` and traced, as the bit cannot count twice on silicon.

EXTI lines 0..4 have their own NVIC vectors, 5..9 share ``EXTI9_5`` and 10..15 share
``EXTI15_10``; the request of a vector is asserted while any of its lines has ``PR & IMR``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from firmware_model.mcu._core import NEVER, Core
from firmware_model.mcu._errors import ScheduleError
from firmware_model.mcu._irq import exti_irq
from firmware_model.mcu._trace import TraceKind

if TYPE_CHECKING:
    from firmware_model.mcu._batch import ExtiBatchPath

N_PINS: Final = 16
_LOST: Final = int(TraceKind.LOST)

EdgeListener = Callable[[NDArray[np.int64], NDArray[np.uint8], NDArray[np.uint8]], None]
#: A listener's retraction: forget the edges at the cycle given or later (never reached yet).
EdgeRetract = Callable[[int], None]


class Gpio:
    """One GPIO input port (16 pins) driven by the world.

    The buffered edge timeline holds only real level changes, each with the IDR value after it.
    """

    def __init__(self, core: Core) -> None:
        self._core = core
        self._cyc: NDArray[np.int64] = np.zeros(0, np.int64)
        self._line: NDArray[np.uint8] = np.zeros(0, np.uint8)
        self._lvl: NDArray[np.uint8] = np.zeros(0, np.uint8)
        self._idr: NDArray[np.int64] = np.zeros(0, np.int64)
        self._base_idr = 0  # IDR before the first buffered edge
        self._last_idr = 0  # IDR after the last scheduled edge
        self._last_cycle = -1
        self._listeners: list[EdgeListener] = []
        self._retracts: list[EdgeRetract | None] = []
        # Cycles of ignored (redundant) events still ahead, for an exact retraction.
        self._redundant_at: NDArray[np.int64] = np.zeros(0, np.int64)
        self._exti: Exti | None = None
        #: Scheduled events that did not change their pin's level (ignored, counted).
        self.redundant_edges = 0
        #: Real edges scheduled so far.
        self.edges_scheduled = 0

    # ---------------------------------------------------------------- world side
    def set_levels(self, levels: int) -> None:
        """Set the initial pin levels (bit n = pin n) before any edge is scheduled."""
        if self._last_cycle >= 0 or self._core.now != 0:
            raise ScheduleError("initial pin levels can only be set before the first edge")
        if not 0 <= levels < 1 << N_PINS:
            raise ValueError(f"levels: expected a 16-bit mask, got {levels!r}")
        self._base_idr = self._last_idr = levels

    def schedule_edges(self, cycles: ArrayLike, lines: ArrayLike, levels: ArrayLike) -> None:
        """Schedule pin changes: ``levels[i]`` (0/1) on pin ``lines[i]`` at ``cycles[i]``.

        Cycles must be non-decreasing, not before the current cycle and not before the last
        edge scheduled; simultaneous edges are applied in array order. An event that repeats
        its pin's current level is not an edge: it is ignored and counted.

        Raises:
            ScheduleError: out-of-order or past cycles, a pin outside 0..15, a level not 0/1.
        """
        cyc = np.asarray(cycles, dtype=np.int64)
        line = np.asarray(lines)
        lvl = np.asarray(levels)
        if cyc.ndim != 1 or line.shape != cyc.shape or lvl.shape != cyc.shape:
            raise ScheduleError("cycles, lines and levels must be 1-D arrays of one length")
        n = cyc.size
        if n == 0:
            return
        if line.dtype != np.uint8:
            if line.min() < 0 or line.max() >= N_PINS:
                raise ScheduleError(f"pin numbers must be 0..{N_PINS - 1}")
            line = line.astype(np.uint8)
        elif line.max() >= N_PINS:
            raise ScheduleError(f"pin numbers must be 0..{N_PINS - 1}")
        if lvl.dtype != np.uint8:
            if lvl.min() < 0:
                raise ScheduleError("levels must be 0 or 1")
            lvl = lvl.astype(np.uint8)
        if lvl.max() > 1:
            raise ScheduleError("levels must be 0 or 1")
        first = int(cyc[0])
        if first < self._core.now or first < self._last_cycle:
            raise ScheduleError(
                f"edge at cycle {first} is in the past (now {self._core.now}, "
                f"last scheduled {self._last_cycle})"
            )
        if n > 1 and np.any(cyc[1:] < cyc[:-1]):
            raise ScheduleError("edge cycles must be non-decreasing")
        bits = np.left_shift(np.int64(1), line.astype(np.int64))
        idr = np.bitwise_xor.accumulate(bits) ^ self._last_idr
        if not np.array_equal((idr >> line) & 1, lvl):
            cyc, line, lvl, idr = self._drop_redundant(cyc, line, lvl)
            if cyc.size == 0:
                return
        self._last_cycle = int(cyc[-1])
        self._last_idr = int(idr[-1])
        self.edges_scheduled += int(cyc.size)
        # Drop edges already in the past; keep the IDR they produced as the base.
        now = self._core.now
        keep = int(np.searchsorted(self._cyc, now, "left"))
        if keep > 0:
            self._base_idr = int(self._idr[keep - 1])
        self._cyc = np.concatenate((self._cyc[keep:], cyc))
        self._line = np.concatenate((self._line[keep:], line))
        self._lvl = np.concatenate((self._lvl[keep:], lvl))
        self._idr = np.concatenate((self._idr[keep:], idr))
        for listener in self._listeners:
            listener(cyc, line, lvl)
        if self._exti is not None:
            self._exti.rebuild(now)

    def _drop_redundant(
        self, cyc: NDArray[np.int64], line: NDArray[np.uint8], lvl: NDArray[np.uint8]
    ) -> tuple[NDArray[np.int64], NDArray[np.uint8], NDArray[np.uint8], NDArray[np.int64]]:
        """Slow path: remove events that repeat their pin's level."""
        real = np.ones(cyc.size, bool)
        for pin in np.unique(line).tolist():
            sel = np.flatnonzero(line == pin)
            seq = lvl[sel]
            prev = np.concatenate(([(self._last_idr >> pin) & 1], seq[:-1]))
            real[sel] = seq != prev
        self.redundant_edges += int(cyc.size - np.count_nonzero(real))
        ahead = self._redundant_at
        ahead = ahead[int(ahead.searchsorted(self._core.now)) :]
        self._redundant_at = np.concatenate((ahead, cyc[~real]))
        cyc, line, lvl = cyc[real], line[real], lvl[real]
        bits = np.left_shift(np.int64(1), line.astype(np.int64))
        idr = np.bitwise_xor.accumulate(bits) ^ self._last_idr
        return cyc, line, lvl, idr

    def retract_edges(self, from_cycle: int) -> int:
        """Withdraw every scheduled event at ``from_cycle`` or later, as if it had never been
        scheduled (the world's future changed: a command); returns the real edges withdrawn.

        Nothing at or after ``from_cycle`` has been processed (``from_cycle >= now``), so the
        run goes on exactly as if only the earlier events had been scheduled; the same events
        scheduled again give the same run.

        Raises:
            ScheduleError: ``from_cycle`` is before the current cycle.
        """
        now = self._core.now
        if from_cycle < now:
            raise ScheduleError(f"retract at cycle {from_cycle}: now is {now}")
        k = int(self._cyc.searchsorted(from_cycle, "left"))
        n = int(self._cyc.size) - k
        r = self._redundant_at
        j = int(r.searchsorted(from_cycle, "left"))
        if n == 0 and j == r.size:
            return 0
        for retract in self._retracts:
            if retract is not None:
                retract(from_cycle)
        self.redundant_edges -= int(r.size) - j
        self._redundant_at = r[:j]
        if n:
            self._cyc = self._cyc[:k]
            self._line = self._line[:k]
            self._lvl = self._lvl[:k]
            self._idr = self._idr[:k]
            self.edges_scheduled -= n
            self._last_idr = int(self._idr[-1]) if k else self._base_idr
            self._last_cycle = int(self._cyc[-1]) if k else min(self._last_cycle, now - 1)
            if self._exti is not None:
                self._exti.rebuild(now)
        return n

    def connect(
        self, pins: tuple[int, ...], listener: EdgeListener, retract: EdgeRetract | None = None
    ) -> None:
        """Feed every future real edge to ``listener`` (a timer input stage on ``pins``);
        ``retract(cycle)`` is called when the edges from ``cycle`` on are withdrawn."""
        for pin in pins:
            if not 0 <= pin < N_PINS:
                raise ValueError(f"pin: expected 0..{N_PINS - 1}, got {pin}")
        self._listeners.append(listener)
        self._retracts.append(retract)

    # ----------------------------------------------------------------- registers
    @property
    def idr(self) -> int:
        """GPIOx_IDR: pin levels seen at the current cycle (edges of earlier cycles)."""
        k = int(self._cyc.searchsorted(self._core.now))
        return int(self._idr[k - 1]) if k > 0 else self._base_idr

    def idr_at(
        self, cycles: NDArray[np.int64], after: NDArray[np.int64] | None = None
    ) -> NDArray[np.int64]:
        """IDR seen by reads at each of ``cycles`` (all >= the oldest buffered edge).

        ``after[i]``, when given (at least 1), is the index of a buffered edge such that every
        edge before it is earlier than ``cycles[i]`` (a read by the handler of edge
        ``after[i] - 1``): the search starts there, and most reads (no edge between the
        handler's own and its start) need none.
        """
        cyc = self._cyc
        if after is not None:
            n = cyc.size
            behind = (after < n) & (cyc[np.minimum(after, n - 1)] < cycles)  # a later edge too
            if behind.any():
                after = after.copy()
                after[behind] = np.searchsorted(cyc, cycles[behind], "left")
            return self._idr[after - 1]
        k = np.searchsorted(cyc, cycles, "left")
        out = self._idr[np.maximum(k - 1, 0)] if self._idr.size else np.zeros(k.size, np.int64)
        return np.where(k > 0, out, self._base_idr)


class Exti:
    """EXTI controller: edge selection, pending bits, lost-edge counting.

    It is also the pin-edge event stream that the run loop polls, and the entry of the batched
    fast path (:mod:`firmware_model.mcu._batch`).
    """

    def __init__(self, core: Core, gpio: Gpio) -> None:
        self._core = core
        self._gpio = gpio
        gpio._exti = self
        self._imr = 0
        self._rtsr = 0
        self._ftsr = 0
        self._pr = 0
        self._line_exc = [exti_irq(n) + 16 for n in range(N_PINS)]
        # Lines of each vector's request, by exception number.
        self._exc_lines: dict[int, int] = {}
        for n, exc in enumerate(self._line_exc):
            self._exc_lines[exc] = self._exc_lines.get(exc, 0) | (1 << n)
        self._tcyc: NDArray[np.int64] = np.zeros(0, np.int64)
        self._tline: NDArray[np.int64] = np.zeros(0, np.int64)
        self._tpin: NDArray[np.int64] = np.zeros(0, np.int64)  # index of each in the GPIO edges
        # The trigger cycles as Python ints without a copy, and their count: the run loop and
        # the fast path read one at a time (a numpy scalar costs several times more).
        self._tcyc_v = self._tcyc.data
        self._tcount = 0
        self._tptr = 0
        self.next_cycle = NEVER
        self._lost_edges = [0] * N_PINS
        self._requests = [0] * N_PINS
        self.batch_path: ExtiBatchPath | None = None
        self.rebuilds = 0  # bumped whenever the trigger stream is recomputed

    @property
    def lost_edges(self) -> list[int]:
        """Per line: edges lost because the line's pending bit was still set."""
        if self.batch_path is not None:
            self.batch_path.flush()
        return list(self._lost_edges)

    @property
    def requests(self) -> list[int]:
        """Per line: edges that set the pending bit."""
        if self.batch_path is not None:
            self.batch_path.flush()
        return list(self._requests)

    # ----------------------------------------------------------------- registers
    @property
    def imr(self) -> int:
        """EXTI_IMR: bit n unmasks line n."""
        return self._imr

    @imr.setter
    def imr(self, value: int) -> None:
        self._imr = self._check16("imr", value)
        self._changed()

    @property
    def rtsr(self) -> int:
        """EXTI_RTSR: bit n selects rising edges of line n."""
        return self._rtsr

    @rtsr.setter
    def rtsr(self, value: int) -> None:
        self._rtsr = self._check16("rtsr", value)
        self._changed()

    @property
    def ftsr(self) -> int:
        """EXTI_FTSR: bit n selects falling edges of line n."""
        return self._ftsr

    @ftsr.setter
    def ftsr(self, value: int) -> None:
        self._ftsr = self._check16("ftsr", value)
        self._changed()

    @property
    def pr(self) -> int:
        """EXTI_PR: pending bits. Writing 1 to a bit clears it (rc_w1)."""
        return self._pr

    @pr.setter
    def pr(self, value: int) -> None:
        mask = self._check16("pr", value)
        cleared = self._pr & mask
        if cleared:
            self._pr &= ~mask
            self._update_levels(cleared)

    def configure(self, lines: int, *, rising: bool = True, falling: bool = True) -> None:
        """Unmask ``lines`` (bit mask) with the given edge selection (IMR, RTSR, FTSR)."""
        lines = self._check16("lines", lines)
        self._imr |= lines
        self._rtsr = self._rtsr | lines if rising else self._rtsr & ~lines
        self._ftsr = self._ftsr | lines if falling else self._ftsr & ~lines
        self._changed()

    @staticmethod
    def _check16(name: str, value: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 1 << 16:
            raise ValueError(f"EXTI {name}: expected a 16-bit mask, got {value!r}")
        return value

    def _update_levels(self, lines: int) -> None:
        core = self._core
        now = core.now
        active = self._pr & self._imr
        if lines < 32:  # only the dedicated vectors EXTI0..4 (the common case)
            while lines:
                line = (lines & -lines).bit_length() - 1
                lines &= lines - 1
                core.set_level(self._line_exc[line], bool(active >> line & 1), now)
            return
        for exc, mask in self._exc_lines.items():
            if mask & lines:
                core.set_level(exc, bool(active & mask), now)

    def _changed(self) -> None:
        self._update_levels(0xFFFF)
        self.rebuild(self._core.now)

    # ------------------------------------------------------------- event stream
    def rebuild(self, from_cycle: int) -> None:
        """Recompute the trigger stream for buffered edges at ``from_cycle`` or later."""
        self.rebuilds += 1
        if not self._imr:  # no line unmasked (e.g. encoders counted by timers): no events
            self._tcyc = np.zeros(0, np.int64)
            self._tline = np.zeros(0, np.int64)
            self._tpin = np.zeros(0, np.int64)
        else:
            self._rebuild(from_cycle)
        self._tcyc_v = self._tcyc.data
        self._tcount = len(self._tcyc_v)
        self._tptr = 0
        self.next_cycle = self._tcyc_v[0] if self._tcount else NEVER

    def _rebuild(self, from_cycle: int) -> None:
        """The trigger arrays of the buffered edges at ``from_cycle`` or later (some line is
        unmasked)."""
        g = self._gpio
        k0 = int(np.searchsorted(g._cyc, from_cycle, "left"))
        line = g._line[k0:]
        both = self._imr & self._rtsr & self._ftsr  # lines whose every edge triggers
        pins = np.flatnonzero(np.bincount(line, minlength=N_PINS))
        if not int(np.bitwise_or.reduce(1 << pins)) & ~both:  # (the encoders' common case)
            self._tcyc = g._cyc[k0:]
            self._tline = line.astype(np.int64)
            self._tpin = np.arange(k0, g._cyc.size, dtype=np.int64)
        else:
            sel = self._imr & np.where(g._lvl[k0:] == 1, self._rtsr, self._ftsr)
            trig = k0 + np.flatnonzero((sel >> line) & 1)
            self._tcyc = g._cyc[trig]
            self._tline = g._line[trig].astype(np.int64)
            self._tpin = trig

    # ------------------------------------------------------- fast-path interface
    @property
    def line_vectors(self) -> tuple[int, ...]:
        """The NVIC exception number of each line's vector (lines 0..15)."""
        return tuple(self._line_exc)

    @property
    def cursor(self) -> int:
        """Index of the next trigger edge to process in the current trigger stream."""
        return self._tptr

    def triggers(self, start: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Cycles and lines of the trigger edges from index ``start`` on (views, read-only)."""
        return self._tcyc[start:], self._tline[start:]

    def idr_read_by(
        self, triggers: NDArray[np.int64], cycles: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        """GPIO IDR read at each of ``cycles`` by the handler of trigger edge ``triggers[i]``
        (an index in the current trigger stream; each read comes after its edge)."""
        return self._gpio.idr_at(cycles, self._tpin[triggers] + 1)

    def seek(self, index: int) -> None:
        """The trigger edges before ``index`` were served (by a fast path)."""
        self._tptr = index
        self.next_cycle = self._tcyc_v[index] if index < self._tcount else NEVER

    def count_served(self, requests: list[int], lost: list[int]) -> None:
        """Add a fast path's per-line counts of requests and lost edges."""
        for line in range(N_PINS):
            self._requests[line] += requests[line]
            self._lost_edges[line] += lost[line]

    def fire(self, cycle: int) -> None:
        """Process the trigger edges at ``cycle`` (run loop)."""
        core = self._core
        tcyc = self._tcyc_v
        n = self._tcount
        ptr = self._tptr
        while ptr < n and tcyc[ptr] == cycle:
            line = int(self._tline[ptr])
            ptr += 1
            bit = 1 << line
            if self._pr & bit:
                self._lost_edges[line] += 1
                if core.trace is not None:
                    core.trace.append((cycle, _LOST, line))
            else:
                self._pr |= bit
                self._requests[line] += 1
                core.set_level(self._line_exc[line], True, cycle)
        core.events += ptr - self._tptr
        self._tptr = ptr
        self.next_cycle = tcyc[ptr] if ptr < n else NEVER

    def batch(self, heap_next: int, until: int) -> bool:
        """Run the batched fast path from the next trigger edge (the next heap event is at
        ``heap_next``, the run ends at ``until``); False if the scalar kernel must serve it."""
        if self.batch_path is None:
            return False
        return self.batch_path.run(heap_next, until)
