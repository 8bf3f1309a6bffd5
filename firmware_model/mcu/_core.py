"""Event kernel, Cortex-M4 exception model (NVIC + CPU occupancy) and the run loop.

Time is an integer count of CPU cycles. Within one cycle the model processes, in order:

1. the CPU transition due at that cycle, if any (a handler start, a body end, an exit end);
2. GPIO edges that trigger EXTI, in the order they were scheduled;
3. other peripheral events, in the order they were scheduled (heap of ``(cycle, seq, fn)``);
4. the NVIC decision: take, late-arrive, preempt, tail-chain, exit or stay.

Exception timing (Cortex-M4 with zero-wait-state memory, as documented in ARM's Cortex-M4
Technical Reference Manual, "Exception model" / interrupt latency):

- entry (stacking + vector fetch): 12 cycles from the request to the handler's first cycle;
- exit (unstacking): 10 cycles;
- tail-chaining from one handler to the next pending one: 6 cycles;
- late arrival: a strictly higher-priority request arriving during an entry or a tail-chain
  takes it over; it starts at ``max(planned start, request + 6)`` (the vector is fetched
  again) and the displaced one stays pending;
- pop preemption: a request arriving during an exit abandons the unstacking; its handler
  starts 6 cycles after the request (a tail-chain from that point);
- preemption only by a strictly higher priority (lower number); equal priorities are taken
  in exception-number order, never preempting each other;
- interrupt lines are level-sensitive as on STM32: a pending bit is set when the peripheral's
  request rises and again at the end of the handler if the request is still asserted.

A handler is a Python callable that runs at the first cycle of the handler and returns the
cycles its path costs (at least 1). Its reads see the state at that cycle (events of earlier
cycles) and its writes take effect at that cycle, unless it defers them with
:meth:`Core.after` / :meth:`Core.at_end`. The CPU is then busy for the cost, stretched by
any preemption. Sleep-mode wake-up adds no latency (RM0090, "Sleep mode": wakeup latency
none), so an idle CPU sleeping in WFI takes a request in 12 cycles.
"""

from __future__ import annotations

import bisect
import heapq
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Final

from firmware_model.mcu._errors import HandlerError, McuHalted
from firmware_model.mcu._irq import N_EXCEPTIONS, irq_name
from firmware_model.mcu._trace import TraceKind, TraceRecord

if TYPE_CHECKING:
    from firmware_model.mcu._gpio import Exti

#: A cycle later than any simulated time (the largest int the compiled build keeps unboxed:
#: comparisons with it stay machine-word operations).
NEVER: Final = (1 << 62) - 1

#: Cortex-M4 exception timing in cycles.
ENTRY_CYCLES: Final = 12
EXIT_CYCLES: Final = 10
TAIL_CHAIN_CYCLES: Final = 6
LATE_ARRIVAL_CYCLES: Final = 6

#: Priority of thread mode: lower than any interrupt (priorities are 0..15 on STM32F4).
THREAD_PRIORITY: Final = 256
PRIORITY_LEVELS: Final = 16

# CPU phases.
IDLE: Final = 0  # thread mode, sleeping in WFI
ENTRY: Final = 1  # stacking / vector fetch / tail-chain towards ``_target``
BODY: Final = 2  # running the innermost active handler
EXIT: Final = 3  # unstacking after a handler
DECIDE: Final = 4  # a body just ended: tail-chain or exit is decided at the end of this cycle

_PEND: Final = int(TraceKind.PEND)
_START: Final = int(TraceKind.START)
_END: Final = int(TraceKind.END)
_PREEMPT: Final = int(TraceKind.PREEMPT)
_RESUME: Final = int(TraceKind.RESUME)
_SLEEP: Final = int(TraceKind.SLEEP)
_HALT: Final = int(TraceKind.HALT)

Handler = Callable[[], int]


class _Frame:
    """One active handler invocation."""

    __slots__ = ("cost", "deferred", "exc", "prio", "progress", "resumed_at")

    def __init__(self, exc: int, prio: int, resumed_at: int) -> None:
        self.exc = exc
        self.prio = prio
        self.cost = 0
        self.progress = 0  # body cycles executed up to ``resumed_at``
        self.resumed_at = resumed_at
        # (body offset in cycles, sequence, callable); None while there is none.
        self.deferred: list[tuple[int, int, Callable[[], None]]] | None = None


def _cost_of(returned: object, exc: int) -> int:
    """A handler's cycle cost that is not a plain int >= 1: an int subclass such as
    :class:`Cost` is taken as it is; anything else is a :class:`HandlerError`."""
    if not isinstance(returned, int) or isinstance(returned, bool):
        raise HandlerError(
            f"handler of {irq_name(exc - 16)} returned {returned!r}: expected its cycle cost"
        )
    if returned < 1:
        raise HandlerError(
            f"handler of {irq_name(exc - 16)} returned {returned} cycles: expected at least 1"
        )
    return returned


class Core:
    """Clock, event heap, NVIC and CPU occupancy of one MCU."""

    def __init__(self, hclk_hz: int, *, trace: bool = False) -> None:
        self.hclk_hz = hclk_hz
        self.now = 0
        self._heap: list[tuple[int, int, Callable[[int], None]]] = []
        self._seq = 0
        # NVIC, indexed by exception number (irq + 16).
        n = N_EXCEPTIONS
        self._prio = [0] * n
        self._rank = [e for e in range(n)]  # priority * 256 + exception number
        self._enabled = [False] * n
        # (Each returns its cycle cost, a Handler; held as returning ``object`` so that the
        # compiled build does not turn a broken contract into a TypeError: see _start.)
        self._handlers: list[Callable[[], object] | None] = [None] * n
        self._batch: list[Any] = [None] * n
        self._level = [False] * n
        self._pending: dict[int, int] = {}  # exception -> cycle its pending bit was set
        self._dirty = False
        self._basepri = THREAD_PRIORITY
        self._primask = False
        self._mask = THREAD_PRIORITY  # interrupts of priority >= this are masked
        # CPU.
        self._phase = IDLE
        self._cpu_next = NEVER
        self._target = -1
        self._phase_start = 0
        self._exit_exc = -1
        self._stack: list[_Frame] = []
        self._busy_since = 0
        self._busy_total = 0
        # Statistics per exception.
        self.st_count = [0] * n
        self.st_lat_sum = [0] * n
        self.st_lat_max = [-1] * n
        self.st_lat_min = [NEVER] * n
        self.st_body = [0] * n
        self.st_overhead = [0] * n
        self.events = 0
        self.trace: list[TraceRecord] | None = [] if trace else None
        # Peripheral hooks.
        self._lazy: list[Callable[[int], None]] = []
        #: The GPIO edge stream the run loop polls directly (it is the busiest input).
        self.pins: Exti | None = None
        self.flushers: list[Callable[[], None]] = []  # fold deferred fast-path statistics
        self.halt_hooks: list[Callable[[], None]] = []  # complete deferred fast-path work
        self.event_seq = 0  # sequence number of the heap event being processed
        self.batch_enabled = True
        self.version = 0  # bumped on every NVIC configuration change (fast-path caches)
        self.halted: str | None = None
        self.halt_cycle = -1

    # ----------------------------------------------------------------- scheduling
    def schedule(self, cycle: int, fn: Callable[[int], None]) -> int:
        """Call ``fn(cycle)`` at ``cycle`` (ties: in scheduling order); returns the event's
        sequence number (for :meth:`cancel`)."""
        if cycle < self.now:
            raise ValueError(f"cannot schedule at cycle {cycle}: now is {self.now}")
        self._seq += 1
        heapq.heappush(self._heap, (cycle, self._seq, fn))
        return self._seq

    def cancel(self, seq: int) -> None:
        """Withdraw the pending event ``seq`` (an event that would find nothing to do: it is
        neither run nor counted in :attr:`events`); no effect if it is not pending."""
        heap = self._heap
        for i, ev in enumerate(heap):
            if ev[1] == seq:
                last = heap.pop()
                if i < len(heap):
                    heap[i] = last
                    heapq.heapify(heap)
                return

    def next_seq(self) -> int:
        """A sequence number for an event kept outside the heap (it orders like one)."""
        self._seq += 1
        return self._seq

    def push(self, cycle: int, seq: int, fn: Callable[[int], None]) -> None:
        """Put an event with a sequence number from :meth:`next_seq` into the heap."""
        heapq.heappush(self._heap, (cycle, seq, fn))

    def add_lazy(self, sync: Callable[[int], None]) -> None:
        """Register ``sync(cycle)``, called before every handler start and deferred write."""
        self._lazy.append(sync)

    # ----------------------------------------------------------------------- NVIC
    def set_priority(self, exc: int, priority: int) -> None:
        if isinstance(priority, bool) or not isinstance(priority, int):
            raise ValueError(f"priority: expected an int 0..15, got {priority!r}")
        if not 0 <= priority < PRIORITY_LEVELS:
            raise ValueError(f"priority: expected 0..{PRIORITY_LEVELS - 1}, got {priority}")
        self._prio[exc] = priority
        self._rank[exc] = priority * 256 + exc
        self._dirty = True
        self.version += 1

    def set_handler(self, exc: int, handler: Handler | None, batch: Any = None) -> None:
        self._handlers[exc] = handler
        self._batch[exc] = batch
        self.version += 1

    def set_enabled(self, exc: int, enabled: bool) -> None:
        self._enabled[exc] = enabled
        self._dirty = True
        self.version += 1

    def pend(self, exc: int, cycle: int) -> None:
        """Set the pending bit of ``exc`` (no effect if already pending)."""
        if exc not in self._pending:
            self._pending[exc] = cycle
            self._dirty = True
            if self.trace is not None:
                self.trace.append((cycle, _PEND, exc - 16))

    def unpend(self, exc: int) -> None:
        self._pending.pop(exc, None)

    def set_level(self, exc: int, level: bool, cycle: int) -> None:
        """A peripheral's interrupt request line changed; a rising level pends it."""
        if level and not self._level[exc]:
            self._level[exc] = True
            self.pend(exc, cycle)
        elif not level:
            self._level[exc] = False

    def is_active(self, exc: int) -> bool:
        return any(f.exc == exc for f in self._stack) or (
            self._phase in (EXIT, DECIDE) and self._exit_exc == exc
        )

    def set_basepri(self, priority: int) -> None:
        """BASEPRI: mask interrupts of priority >= ``priority`` (0 or 256: no masking)."""
        self._basepri = THREAD_PRIORITY if priority == 0 else priority
        self._update_mask()

    def set_primask(self, masked: bool) -> None:
        """PRIMASK (``cpsid i`` / ``cpsie i``): mask every configurable interrupt."""
        self._primask = masked
        self._update_mask()

    def _update_mask(self) -> None:
        self._mask = 0 if self._primask else self._basepri
        self._dirty = True
        self.version += 1

    # ------------------------------------------------------------ deferred writes
    def _running_frame(self, what: str) -> _Frame:
        if self._phase != BODY or not self._stack:
            raise HandlerError(f"{what} is only allowed inside a running handler")
        return self._stack[-1]

    def after(self, body_cycles: int, fn: Callable[[], None]) -> None:
        """Run ``fn`` when the running handler has executed ``body_cycles`` of its body.

        Preemption stretches the delay: it counts the handler's own cycles. ``body_cycles``
        must not exceed the cost the handler returns.
        """
        frame = self._running_frame("after()")
        if isinstance(body_cycles, bool) or not isinstance(body_cycles, int) or body_cycles < 0:
            raise ValueError(f"after(): expected body cycles >= 0, got {body_cycles!r}")
        self._defer(frame, frame.progress + (self.now - frame.resumed_at) + body_cycles, fn)

    def at_end(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` at the last cycle of the running handler's body (before its exit)."""
        frame = self._running_frame("at_end()")
        self._defer(frame, -1, fn)

    def _defer(self, frame: _Frame, offset: int, fn: Callable[[], None]) -> None:
        self._seq += 1
        if frame.deferred is None:
            frame.deferred = []
        if frame.cost == 0:
            # Called by the handler itself: resolved once it returns its cost.
            frame.deferred.append((offset, self._seq, fn))
            return
        # Called by a deferred write: the cost is known, keep the list sorted.
        bisect.insort(frame.deferred, (self._check_offset(frame, offset), self._seq, fn))

    @staticmethod
    def _check_offset(frame: _Frame, offset: int) -> int:
        if offset < 0:
            return frame.cost
        if offset > frame.cost:
            raise HandlerError(
                f"handler of {irq_name(frame.exc - 16)}: a deferred write at body cycle "
                f"{offset} lies beyond its declared cost of {frame.cost} cycles"
            )
        return offset

    # ------------------------------------------------------------------- CPU steps
    def _start(self, t: int) -> None:
        """The entry to ``_target`` completes: its handler runs now."""
        exc = self._target
        req = self._pending.pop(exc, None)
        if req is None or not self._enabled[exc]:
            self._target_vanished(t, exc, req)
            return
        frame = _Frame(exc, self._prio[exc], t)
        self._stack.append(frame)
        self._phase = BODY
        lat = t - req
        # (``x[i] = x[i] + n``, not ``x[i] += n``: the compiled build adds list items as
        # machine ints only in this form.)
        self.st_count[exc] = self.st_count[exc] + 1
        self.st_lat_sum[exc] = self.st_lat_sum[exc] + lat
        if lat > self.st_lat_max[exc]:
            self.st_lat_max[exc] = lat
        if lat < self.st_lat_min[exc]:
            self.st_lat_min[exc] = lat
        self.st_overhead[exc] = self.st_overhead[exc] + t - self._phase_start
        if self.trace is not None:
            self.trace.append((t, _START, exc - 16))
        for sync in self._lazy:
            sync(t)
        handler = self._handlers[exc]
        if handler is None:
            raise HandlerError(f"{irq_name(exc - 16)} was taken but has no handler registered")
        # (An ``object``: the compiled build checks a value against its declared type, and a
        # handler that breaks its contract must get a HandlerError, not a TypeError.)
        returned = handler()
        cost = returned if type(returned) is int and returned >= 1 else _cost_of(returned, exc)
        frame.cost = cost
        self.st_body[exc] = self.st_body[exc] + cost
        if frame.deferred is None:
            self._cpu_next = t + cost
        else:
            self._cpu_next = t + self._resolve_deferred(frame)

    def _target_vanished(self, t: int, exc: int, req: int | None) -> None:
        """The entry completed but its interrupt was cleared or disabled meanwhile (only
        possible from outside a handler): unstack, as the exception return would."""
        if req is not None:
            self._pending[exc] = req  # disabled, still pending
        self._phase = EXIT
        self._exit_exc = exc
        self._cpu_next = t + EXIT_CYCLES
        self._dirty = True

    def _resolve_deferred(self, frame: _Frame) -> int:
        """Give the deferred writes of a handler that just returned its cost their body
        offsets (``at_end``: the cost) in order; returns the body cycles to the first."""
        deferred = frame.deferred
        assert deferred is not None
        if len(deferred) == 1:  # the common case: one write (an ``at_end`` kick)
            offset, seq, fn = deferred[0]
            if offset < 0 or offset > frame.cost:
                offset = self._check_offset(frame, offset)
                deferred[0] = (offset, seq, fn)
            return offset
        frame.deferred = sorted(
            (self._check_offset(frame, offset), seq, fn) for offset, seq, fn in deferred
        )
        return frame.deferred[0][0]

    @staticmethod
    def _next_checkpoint(frame: _Frame) -> int:
        """Body cycles from ``frame.progress`` to its next deferred write or its end."""
        if frame.deferred:
            return min(frame.deferred[0][0], frame.cost) - frame.progress
        return frame.cost - frame.progress

    def _body_step(self, t: int) -> None:
        frame = self._stack[-1]
        if frame.deferred:
            frame.progress += t - frame.resumed_at
            frame.resumed_at = t
            for sync in self._lazy:
                sync(t)
            while frame.deferred and frame.deferred[0][0] <= frame.progress:
                _off, _seq, fn = frame.deferred.pop(0)
                fn()
            if frame.progress < frame.cost:
                self._cpu_next = t + self._next_checkpoint(frame)
                return
        # The body ends: exception return is decided at the end of this cycle.
        self._stack.pop()
        exc = frame.exc
        if self.trace is not None:
            self.trace.append((t, _END, exc - 16))
        if self._level[exc]:
            self.pend(exc, t)
        self._phase = DECIDE
        self._exit_exc = exc
        self._cpu_next = NEVER
        self._dirty = True

    def _exit_done(self, t: int) -> None:
        exc = self._exit_exc
        self.st_overhead[exc] = self.st_overhead[exc] + t - self._phase_start
        if self._stack:
            frame = self._stack[-1]
            frame.resumed_at = t
            self._phase = BODY
            self._cpu_next = t + self._next_checkpoint(frame)
            if self.trace is not None:
                self.trace.append((t, _RESUME, frame.exc - 16))
        else:
            self._phase = IDLE
            self._cpu_next = NEVER
            self._busy_total += t - self._busy_since
            if self.trace is not None:
                self.trace.append((t, _SLEEP, 0))
        if self._pending:
            self._dirty = True

    def _evaluate(self, t: int) -> None:
        """The NVIC decision at the end of cycle ``t``."""
        self._dirty = False
        phase = self._phase
        best = -1
        best_rank = NEVER
        if self._pending:
            enabled = self._enabled
            rank = self._rank
            for exc in self._pending:
                if enabled[exc] and rank[exc] < best_rank:
                    best_rank = rank[exc]
                    best = exc
        stack = self._stack
        if phase == DECIDE:
            ctx = stack[-1].prio if stack else THREAD_PRIORITY
            if best >= 0 and self._prio[best] < min(ctx, self._mask):
                self._phase = ENTRY
                self._target = best
                self._cpu_next = t + TAIL_CHAIN_CYCLES
                self._phase_start = t
            else:
                self._phase = EXIT
                self._cpu_next = t + EXIT_CYCLES
                self._phase_start = t
            return
        if best < 0:
            return
        bprio = self._prio[best]
        if phase == IDLE:
            if bprio < self._mask:
                self._phase = ENTRY
                self._target = best
                self._cpu_next = t + ENTRY_CYCLES
                self._phase_start = t
                self._busy_since = t
        elif phase == BODY:
            frame = stack[-1]
            if bprio < frame.prio and bprio < self._mask:
                frame.progress += t - frame.resumed_at
                frame.resumed_at = t
                self._phase = ENTRY
                self._target = best
                self._cpu_next = t + ENTRY_CYCLES
                self._phase_start = t
                if self.trace is not None:
                    self.trace.append((t, _PREEMPT, frame.exc - 16))
        elif phase == ENTRY:
            if best != self._target and bprio < self._prio[self._target]:
                self._target = best
                late = t + LATE_ARRIVAL_CYCLES
                if late > self._cpu_next:
                    self._cpu_next = late
        elif phase == EXIT:
            ctx = stack[-1].prio if stack else THREAD_PRIORITY
            if bprio < ctx and bprio < self._mask:
                self.st_overhead[self._exit_exc] += t - self._phase_start
                self._phase = ENTRY
                self._target = best
                self._cpu_next = t + TAIL_CHAIN_CYCLES
                self._phase_start = t

    # -------------------------------------------------------------------- running
    def halt(self, cycle: int, reason: str) -> None:
        """Stop the MCU at ``cycle`` (power cut, reset); the run loop returns."""
        if self.halted is None:
            for hook in self.halt_hooks:
                hook()
            self.halted = reason
            self.halt_cycle = cycle
            if self._phase != IDLE:
                self._busy_total += cycle - self._busy_since
            if self.trace is not None:
                self.trace.append((cycle, _HALT, 0))

    def run(self, until: int, stop_on_sleep: bool = False) -> int:
        """Process every event of cycles ``now .. until-1``; returns the new ``now``.

        With ``stop_on_sleep``, return right after the CPU next goes to sleep (``now`` is then
        that cycle, whose inputs are still to be processed).
        """
        # (A local, not the attribute: a check of the attribute here would narrow it to None
        # for the whole loop in mypy's eyes, and the compiled build then rejects the reason
        # that a handler's halt sets.)
        reason = self.halted
        if reason is not None:
            raise McuHalted(f"the MCU halted at cycle {self.halt_cycle}: {reason}")
        if isinstance(until, bool) or not isinstance(until, int):
            raise ValueError(f"expected an integer cycle, got {until!r}")
        if until >= NEVER:
            raise ValueError(f"cycle {until} is beyond the model's time range")
        if until < self.now:
            raise ValueError(f"cannot run back to cycle {until}: now is {self.now}")
        heap = self._heap
        pins = self.pins
        heappop = heapq.heappop
        while True:
            tc = self._cpu_next
            tp = pins.next_cycle if pins is not None else NEVER
            th = heap[0][0] if heap else NEVER
            t = tc
            if tp < t:
                t = tp
            if th < t:
                t = th
            if self._dirty and self.now < t:
                t = self.now
            if t >= until:
                break
            if (
                pins is not None
                and t == tp
                and not self._dirty
                and self.batch_enabled
                and not stop_on_sleep
                and (tc == NEVER or self._phase == BODY)
                and pins.batch(th, until)
            ):
                if self.halted is not None:
                    return self.now
                continue
            self.now = t
            if tc == t:
                phase = self._phase
                if phase == ENTRY:
                    self._start(t)
                elif phase == BODY:
                    self._body_step(t)
                else:  # EXIT
                    self._exit_done(t)
                if stop_on_sleep and self._phase == IDLE:
                    return t
            if pins is not None and pins.next_cycle == t:
                pins.fire(t)
            while heap and heap[0][0] == t:
                self.events += 1
                _c, self.event_seq, fn = heappop(heap)
                fn(t)
                if self.halted is not None:
                    return self.now
            if self._dirty:
                self._evaluate(t)
        self.now = until
        for sync in self._lazy:  # lazily updated state (DMA memory) is current after a run
            sync(until)
        return until

    # ------------------------------------------------------- fast-path interface
    # What a batched fast path (``_batch.ExtiBatchPath``) may ask of and tell the kernel. It
    # serves a busy period of one priority level only where the kernel would do exactly the
    # same: with the CPU asleep, or inside the body of a lower-priority handler.

    def batch_vector(self, exc: int) -> tuple[Any, int] | None:
        """``(batch object, priority)`` of ``exc`` when a fast path may serve it now: enabled,
        with a handler and a batch form, and not masked by PRIMASK/BASEPRI; else None."""
        batch = self._batch[exc]
        if batch is None or not self._enabled[exc] or self._handlers[exc] is None:
            return None
        prio = self._prio[exc]
        return (batch, prio) if prio < self._mask else None

    def running(self) -> tuple[int, int] | None:
        """``(exception, priority)`` of the handler whose body runs now, or None (the CPU
        sleeps, or is in an entry, exit or tail-chain: see :meth:`may_batch`)."""
        if self._phase == BODY:
            frame = self._stack[-1]
            return frame.exc, frame.prio
        return None

    def may_batch(self) -> bool:
        """A busy period may start from the CPU's phase now: asleep or in a body (not during
        an entry, an exit or a tail-chain)."""
        return self._phase in (IDLE, BODY)

    @property
    def body_checkpoint(self) -> int:
        """The cycle the running body reaches its next deferred write or its end (NEVER
        while the CPU sleeps)."""
        return self._cpu_next

    def next_event_cycle(self) -> int:
        """The cycle of the next peripheral event in the heap (NEVER if none)."""
        return self._heap[0][0] if self._heap else NEVER

    def served_asleep(self, cycles: int) -> None:
        """A fast path served busy periods of ``cycles`` in all, each from sleep to sleep."""
        self._busy_total += cycles

    def served_in_body(self, end: int, cycles: int) -> None:
        """A fast path served busy periods of ``cycles`` in all inside the running body, the
        last ending at ``end``: the body is suspended for them (its checkpoint moves)."""
        frame = self._stack[-1]
        frame.progress += end - frame.resumed_at - cycles
        frame.resumed_at = end
        self._cpu_next += cycles

    def run_events_at(self, t: int) -> bool:
        """Run the heap events of cycle ``t`` (now ``t``), then the NVIC decision if one is
        due; True if the fast path may go on: not halted, and the CPU still in its phase."""
        phase = self._phase
        heap = self._heap
        self.now = t
        while heap and heap[0][0] == t:
            self.events += 1
            _c, self.event_seq, fn = heapq.heappop(heap)
            fn(t)
            if self.halted is not None:
                return False
        if self._dirty:
            self._evaluate(t)
            return self._phase == phase
        return True

    # ------------------------------------------------------------------ reporting
    def busy_cycles(self) -> int:
        """CPU cycles spent outside WFI sleep since cycle 0 (entry, bodies, exits)."""
        for flush in self.flushers:
            flush()
        if self._phase != IDLE and self.halted is None:
            return self._busy_total + self.now - self._busy_since
        return self._busy_total

    def add_batch_stats(
        self,
        exc: int,
        count: int,
        lat_sum: int,
        lat_min: int,
        lat_max: int,
        body: int,
        overhead: int,
    ) -> None:
        """Fold statistics of handler runs computed by a fast path into the totals."""
        self.st_count[exc] += count
        self.st_lat_sum[exc] += lat_sum
        if lat_max > self.st_lat_max[exc]:
            self.st_lat_max[exc] = lat_max
        if lat_min < self.st_lat_min[exc]:
            self.st_lat_min[exc] = lat_min
        self.st_body[exc] += body
        self.st_overhead[exc] += overhead
