"""Batched fast path for EXTI edge interrupts: a window of edges per numpy pass.

When the CPU is asleep with nothing pending and the next events are EXTI edges, the edges up
to the next other event are served in one pass instead of one event each. The pass computes
the exact schedule the scalar kernel would produce:

- an edge whose handler (12-cycle entry, body, 10-cycle exit) ends before the next request
  is "solo": it starts at ``request + 12`` (vectorised);
- the rare clusters of interacting edges (tail-chaining, pop preemption, lost edges) are
  replayed by a small loop with the kernel's rules for one priority level.

Handler costs depend on what the handler reads, which depends on when it starts, so the pass
guesses each cost (the last cost of that line), schedules, reads ``IDR`` at every start, runs
the firmware's batch handler and checks that it returned the guessed costs; if not, it
restores the firmware's state and iterates with the returned costs. Causality makes the
fixed point unique: the cost of invocation ``k`` depends only on reads ``0..k``.

Preconditions (else the scalar kernel runs): every edge of the window is on a dedicated EXTI
vector (lines 0..4) whose handler has a batch form, all these vectors are enabled and share
one priority and one batch object, and no mask (PRIMASK/BASEPRI) stops them. The batch form
must be equivalent to calling the scalar handler once per invocation, where the scalar
handler clears its line's ``EXTI_PR`` bit when it starts, reads only ``GPIO IDR`` and its own
state, and has no other side effect (:class:`ExtiBatchHandler`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from firmware_model.mcu._core import (
    ENTRY_CYCLES,
    EXIT_CYCLES,
    NEVER,
    TAIL_CHAIN_CYCLES,
    Core,
)
from firmware_model.mcu._errors import HandlerError
from firmware_model.mcu._trace import TraceKind

if TYPE_CHECKING:
    from firmware_model.mcu._gpio import Exti, Gpio

_SOLO = ENTRY_CYCLES + EXIT_CYCLES


class ExtiBatchHandler(Protocol):
    """The vectorised form of one or more EXTI handlers (see the module docstring)."""

    def run_batch(
        self, irqs: NDArray[np.int64], idr: NDArray[np.int64], starts: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        """Apply the handler invocations in order and return each one's cycle cost.

        Args:
            irqs: CMSIS IRQ number of each invocation (EXTI0..EXTI4).
            idr: the GPIO IDR value the invocation reads at its start.
            starts: the cycle each invocation starts at.
        """
        ...

    def save(self) -> Any:
        """A snapshot of the state ``run_batch`` changes."""
        ...

    def restore(self, state: Any) -> None:
        """Go back to a snapshot taken by :meth:`save`."""
        ...


class ExtiBatchPath:
    """The fast path bound to one MCU's core, EXTI and GPIO."""

    #: Fewest edges worth a numpy pass (fewer go through the scalar kernel).
    min_edges = 8
    #: Speculation rounds before giving the window to the scalar kernel.
    max_rounds = 4

    def __init__(self, core: Core, exti: Exti, gpio: Gpio) -> None:
        self._core = core
        self._exti = exti
        self._gpio = gpio
        self._guess = np.ones(16, np.int64)
        self._skip_until = -1
        self._line_exc = np.asarray(exti._line_exc, np.int64)
        self._table_version = -1
        self._table: tuple[NDArray[np.bool_], Any, int] = (np.zeros(16, bool), None, -1)
        self._pending: list[tuple[Any, ...]] = []
        self._pending_n = 0
        self._plan: _Plan | None = None
        self._guess_version = 0
        self._last_costs = self._guess
        #: Edges served by the fast path, and windows it served.
        self.edges = 0
        self.windows = 0
        self.fallbacks = 0

    def _line_table(self) -> tuple[NDArray[np.bool_], Any, int]:
        """Which lines can be batched now, their common batch object and priority (the caller
        checks that no EXTI pending bit is set)."""
        core = self._core
        if core.version != self._table_version:
            self._table = self._build_table()
            self._table_version = core.version
        return self._table

    def _build_table(self) -> tuple[NDArray[np.bool_], Any, int]:
        core = self._core
        ok = np.zeros(16, bool)
        obj = None
        prio = -1
        for line in range(5):
            exc = self._exti._line_exc[line]
            batch = core._batch[exc]
            if batch is None or not core._enabled[exc] or core._handlers[exc] is None:
                continue
            if obj is None:
                obj, prio = batch, core._prio[exc]
            if batch is not obj or core._prio[exc] != prio or prio >= core._mask:
                continue
            ok[line] = True
        return ok, obj, prio

    def run(self, limit: int) -> bool:
        """Serve the trigger edges before ``limit``; False if the scalar kernel must."""
        exti = self._exti
        ptr = exti._tptr
        if exti._tcyc_l[ptr] < self._skip_until:
            return False
        tcyc = exti._tcyc
        i1 = int(tcyc.searchsorted(limit))
        if i1 - ptr < self.min_edges or exti._pr:
            return False
        ok, obj, _prio = self._line_table()
        if obj is None:
            return False
        plan = self._plan_for(ptr, ok)
        if plan is None:
            return False
        a = ptr - plan.base
        b = int(plan.sched.period_end.searchsorted(min(limit, plan.cap)))
        if b - a < self.min_edges:
            self._skip_until = limit
            return False
        win = plan.sched.window(a, b)
        r, lines, exc = plan.r[a:b], plan.lines[a:b], plan.exc[a:b]
        if self._serve(win, r, lines, exc, plan.guess[a:b], obj, ptr, 0):
            return True
        # A guessed cost was wrong: the plan is stale. Iterate on every edge before the limit
        # (with other costs a busy period may reach edges past this window).
        self._plan = None
        limit = min(limit, plan.cap)
        j = a + int(plan.r[a:].searchsorted(limit))
        return self._iterate(ptr, plan.r[a:j], plan.lines[a:j], plan.exc[a:j], limit, obj)

    def _plan_for(self, ptr: int, ok: NDArray[np.bool_]) -> _Plan | None:
        """The schedule of every buffered edge from ``ptr`` on, computed once and reused by
        the following windows while it stays valid (same edges, configuration, guesses, and a
        busy period starting at ``ptr``)."""
        exti = self._exti
        key = (self._core.version, exti.rebuilds, self._guess_version)
        plan = self._plan
        if plan is not None and plan.key == key and plan.base <= ptr < plan.base + plan.r.size:
            k = ptr - plan.base
            if k == 0 or plan.sched.period_end[k - 1] <= plan.r[k]:
                return plan
        r = exti._tcyc[ptr:]
        lines = exti._tline[ptr:]
        cap = NEVER
        good = ok[lines]
        if not good.all():
            bad = int(np.argmin(good))
            if bad < self.min_edges:
                return None
            cap = int(r[bad])
            r, lines = r[:bad], lines[:bad]
        exc = self._line_exc[lines]
        guess = self._guess[lines]
        plan = _Plan(key, ptr, cap, r, lines, exc, guess, _schedule(r, exc, guess, NEVER))
        self._plan = plan
        return plan

    def _iterate(
        self,
        ptr: int,
        r: NDArray[np.int64],
        lines: NDArray[np.int64],
        exc: NDArray[np.int64],
        limit: int,
        obj: Any,
    ) -> bool:
        """Speculate on one window until the guessed costs are the returned ones."""
        guess = self._guess[lines]
        for rnd in range(self.max_rounds):
            sched = _schedule(r, exc, guess, limit)
            if sched.accepted < self.min_edges:
                self._skip_until = limit
                return False
            if self._serve(sched, r, lines, exc, guess, obj, ptr, rnd):
                return True
            guess = self._last_costs
        self.fallbacks += 1
        self._skip_until = int(r[-1]) + 1
        return False

    def _serve(
        self,
        sched: _Schedule,
        r: NDArray[np.int64],
        lines: NDArray[np.int64],
        exc: NDArray[np.int64],
        guess: NDArray[np.int64],
        obj: Any,
        ptr: int,
        rnd: int,
    ) -> bool:
        """Run the firmware's batch form on the accepted edges; commit if costs match."""
        m = sched.accepted
        if sched.lost is None:
            order = None
            starts = sched.start[:m]
            irqs = exc[:m] - 16
            expect = guess[:m]
        else:
            handled = np.flatnonzero(~sched.lost[:m])
            order = handled[np.argsort(sched.start[handled], kind="stable")]
            starts = sched.start[order]
            irqs = exc[order] - 16
            expect = guess[order]
        # Every start follows its own edge, so each read has an edge before it.
        g = self._gpio
        idr = g._idr[g._cyc.searchsorted(starts) - 1]
        snapshot = obj.save()
        costs = np.asarray(obj.run_batch(irqs, idr, starts), dtype=np.int64)
        if costs.shape != starts.shape:
            raise HandlerError("batch handler returned bad costs: expected one per run")
        if np.array_equal(costs, expect):
            if rnd:
                self._remember(lines, order, costs, m)
            self._commit(sched, r, lines, exc, order, starts, costs, m)
            exti = self._exti
            exti._tptr = ptr + m
            n = len(exti._tcyc_l)
            exti.next_cycle = exti._tcyc_l[ptr + m] if ptr + m < n else NEVER
            return True
        obj.restore(snapshot)
        if costs.min() < 1:
            raise HandlerError("batch handler returned a cost below 1 cycle")
        nxt = guess.copy()
        if order is None:
            nxt[:m] = costs
        else:
            nxt[order] = costs
        self._last_costs = nxt
        return False

    def _remember(
        self,
        lines: NDArray[np.int64],
        order: NDArray[np.int64] | None,
        costs: NDArray[np.int64],
        m: int,
    ) -> None:
        """Each line's last cost becomes its next guess."""
        seq = lines[:m] if order is None else lines[order]
        rev = seq[::-1]
        uniq, first = np.unique(rev, return_index=True)
        self._guess[uniq] = costs[::-1][first]
        self._guess_version += 1

    def _commit(
        self,
        sched: _Schedule,
        r: NDArray[np.int64],
        lines: NDArray[np.int64],
        exc: NDArray[np.int64],
        order: NDArray[np.int64] | None,
        starts: NDArray[np.int64],
        costs: NDArray[np.int64],
        m: int,
    ) -> None:
        """Account for the window; per-interrupt sums are folded in later by :meth:`flush`."""
        core = self._core
        if order is None:
            ex_inv = exc[:m]
            lat = None
            ovh = None
            line_req = lines[:m]
            line_lost = None
        else:
            lost = sched.lost
            assert lost is not None
            ex_inv = exc[order]
            lat = starts - r[order]
            ovh = sched.ovh_in[order] + sched.ovh_out[order]
            line_req = lines[order]
            line_lost = lines[:m][lost[:m]]
        self._pending.append((ex_inv, lat, costs, ovh, line_req, line_lost))
        self._pending_n += m
        core.events += m
        self.edges += m
        self.windows += 1
        if self._pending_n > 1 << 18:
            self.flush()
        if core.trace is not None:
            self._trace(sched, r, lines, exc, order, costs, m)

    def flush(self) -> None:
        """Fold the deferred statistics of served windows into the MCU's counters."""
        if not self._pending:
            return
        core = self._core
        exti = self._exti
        pend = self._pending
        self._pending = []
        self._pending_n = 0
        ex = np.concatenate([p[0] for p in pend])
        costs = np.concatenate([p[2] for p in pend])
        lat = np.concatenate(
            [p[1] if p[1] is not None else np.full(p[0].size, ENTRY_CYCLES, np.int64) for p in pend]
        )
        ovh = np.concatenate(
            [p[3] if p[3] is not None else np.full(p[0].size, _SOLO, np.int64) for p in pend]
        )
        for e in np.unique(ex).tolist():
            sel = ex == e
            ls = lat[sel]
            core.add_batch_stats(
                e,
                int(ls.size),
                int(ls.sum()),
                int(ls.min()),
                int(ls.max()),
                int(costs[sel].sum()),
                int(ovh[sel].sum()),
            )
        core._busy_total += int(ovh.sum()) + int(costs.sum())
        req = np.bincount(np.concatenate([p[4] for p in pend]), minlength=16)
        lost_parts = [p[5] for p in pend if p[5] is not None and p[5].size]
        lst = np.bincount(np.concatenate(lost_parts), minlength=16) if lost_parts else None
        for line in range(16):
            exti._requests[line] += int(req[line])
            if lst is not None:
                exti._lost_edges[line] += int(lst[line])

    def _trace(
        self,
        sched: _Schedule,
        r: NDArray[np.int64],
        lines: NDArray[np.int64],
        exc: NDArray[np.int64],
        order: NDArray[np.int64] | None,
        costs: NDArray[np.int64],
        m: int,
    ) -> None:
        """Trace records in the kernel's order: CPU transition first, then inputs."""
        if order is None:
            order = np.arange(m)
        lost = sched.lost if sched.lost is not None else np.zeros(m, bool)
        recs: list[tuple[int, int, int, tuple[int, int, int]]] = []
        pend, lost_k = int(TraceKind.PEND), int(TraceKind.LOST)
        start_k, end_k, sleep_k = int(TraceKind.START), int(TraceKind.END), int(TraceKind.SLEEP)
        for i in range(m):
            c = int(r[i])
            if lost[i]:
                recs.append((c, 1, i, (c, lost_k, int(lines[i]))))
            else:
                recs.append((c, 1, i, (c, pend, int(exc[i]) - 16)))
        for j, i in enumerate(order.tolist()):
            s = int(sched.start[i])
            irq = int(exc[i]) - 16
            recs.append((s, 0, 0, (s, start_k, irq)))
            recs.append((s + int(costs[j]), 0, 0, (s + int(costs[j]), end_k, irq)))
        # One sleep per busy period; distinct busy periods end at distinct cycles.
        for f in np.unique(sched.period_end[:m]).tolist():
            recs.append((f, 0, 0, (f, sleep_k, 0)))
        recs.sort(key=lambda x: (x[0], x[1], x[2]))
        assert self._core.trace is not None
        self._core.trace.extend(rec for *_k, rec in recs)


class _Plan:
    """A schedule of the buffered edges from ``base`` on, with its inputs."""

    __slots__ = ("base", "cap", "exc", "guess", "key", "lines", "r", "sched")

    def __init__(
        self,
        key: tuple[int, int, int],
        base: int,
        cap: int,
        r: NDArray[np.int64],
        lines: NDArray[np.int64],
        exc: NDArray[np.int64],
        guess: NDArray[np.int64],
        sched: _Schedule,
    ) -> None:
        self.key = key
        self.base = base
        self.cap = cap  # the first edge the fast path cannot serve (a limit for windows)
        self.r = r
        self.lines = lines
        self.exc = exc
        self.guess = guess
        self.sched = sched


class _Schedule:
    """The exact schedule of a window of EXTI requests at one priority level.

    ``lost``, ``ovh_in`` and ``ovh_out`` are None when every request was solo (latency 12,
    overhead 12 + 10, no edge lost).
    """

    __slots__ = ("accepted", "clustered", "lost", "ovh_in", "ovh_out", "period_end", "start")

    def __init__(self, start: NDArray[np.int64]) -> None:
        self.start = start
        self.lost: NDArray[np.bool_] | None = None
        self.ovh_in: NDArray[np.int64] = start
        self.ovh_out: NDArray[np.int64] = start
        self.period_end = start  # cycle each request's busy period ends (CPU asleep again)
        self.clustered: NDArray[np.int64] | None = None  # prefix count of clustered edges
        self.accepted = 0

    def window(self, a: int, b: int) -> _Schedule:
        """The requests ``a .. b-1`` (whole busy periods) as a schedule of their own."""
        w = _Schedule(self.start[a:b])
        w.period_end = self.period_end[a:b]
        w.accepted = b - a
        cl = self.clustered
        if self.lost is not None and cl is not None and cl[b] != cl[a]:
            w.lost = self.lost[a:b]
            w.ovh_in = self.ovh_in[a:b]
            w.ovh_out = self.ovh_out[a:b]
        return w


def _schedule(
    r: NDArray[np.int64], exc: NDArray[np.int64], cost: NDArray[np.int64], limit: int
) -> _Schedule:
    """Schedule requests ``r`` (non-decreasing) of exceptions ``exc`` with body ``cost``.

    Only busy periods that end (CPU back to sleep) before ``limit`` are accepted.
    """
    s = _Schedule(r + ENTRY_CYCLES)
    busy_end = s.start + cost
    busy_end += EXIT_CYCLES
    inter = np.flatnonzero(r[1:] < busy_end[:-1])
    s.period_end = busy_end
    if inter.size == 0:
        s.accepted = int(busy_end.searchsorted(limit))
        return s
    # Clusters: replay with the kernel's rules; edges outside clusters stay solo.
    n = r.size
    s.lost = np.zeros(n, bool)
    s.ovh_in = np.full(n, ENTRY_CYCLES, np.int64)
    s.ovh_out = np.full(n, EXIT_CYCLES, np.int64)
    period_end = busy_end
    clustered = np.zeros(n + 1, np.int64)
    free = 0
    r_l = r.tolist()
    exc_l = exc.tolist()
    cost_l = cost.tolist()
    for k in inter.tolist():
        if k < free:
            continue
        j, f = _cluster(k, r_l, exc_l, cost_l, s)
        period_end[k:j] = f
        clustered[k + 1 : j + 1] = 1
        free = j
    s.clustered = np.cumsum(clustered)
    s.accepted = int(period_end.searchsorted(limit))
    return s


def _cluster(
    k: int, r: list[int], exc: list[int], cost: list[int], s: _Schedule
) -> tuple[int, int]:
    """Replay one busy period from request ``k`` (CPU idle); returns (end index, sleep cycle)."""
    idle, entry, body, exit_, decide = 0, 1, 2, 3, 4
    n = len(r)
    pend: dict[int, int] = {}
    phase = idle
    cpu_next = NEVER
    target = -1
    phase_start = 0
    cur = -1
    i = k
    start = s.start
    ovh_in = s.ovh_in
    ovh_out = s.ovh_out
    lost = s.lost
    assert lost is not None
    while True:
        t_in = r[i] if i < n else NEVER
        t = cpu_next if cpu_next <= t_in else t_in
        # 1. the CPU transition of this cycle
        if cpu_next == t:
            if phase == entry:
                j = pend.pop(target)
                start[j] = t
                ovh_in[j] = t - phase_start
                ovh_out[j] = 0
                cur = j
                phase = body
                cpu_next = t + cost[j]
            elif phase == body:
                phase = decide
                cpu_next = NEVER
            else:  # exit completes: back to sleep
                ovh_out[cur] += t - phase_start
                return i, t
        # 2. the inputs of this cycle
        while i < n and r[i] == t:
            e = exc[i]
            if e in pend:
                lost[i] = True
            else:
                pend[e] = i
            i += 1
        # 3. the NVIC decision (one priority level: no preemption, no late arrival)
        if phase == decide:
            if pend:
                target = min(pend)
                phase = entry
                cpu_next = t + TAIL_CHAIN_CYCLES
            else:
                phase = exit_
                cpu_next = t + EXIT_CYCLES
            phase_start = t
        elif phase == idle:
            target = min(pend)
            phase = entry
            cpu_next = t + ENTRY_CYCLES
            phase_start = t
        elif phase == exit_ and pend:
            ovh_out[cur] += t - phase_start
            target = min(pend)
            phase = entry
            cpu_next = t + TAIL_CHAIN_CYCLES
            phase_start = t
