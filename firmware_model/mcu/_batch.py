"""Batched fast path for EXTI edge interrupts: a whole window of edges in a few passes.

When every encoder edge is an interrupt, one kernel event per edge costs microseconds of
Python. The fast path instead plans the buffered trigger edges once (a *plan*) and serves
them busy period by busy period in bulk, with the exact schedule the scalar kernel would
produce:

- an edge whose handler (12-cycle entry, body, 10-cycle exit) ends before the next request
  is "solo": it starts at ``request + 12`` (vectorised);
- the rare clusters of interacting edges (tail-chaining, pop preemption, lost edges) are
  replayed by a small loop with the kernel's rules for one priority level.

**Contexts.** A busy period of the EXTI level is context-free, and served from the plan, when
it begins with the CPU asleep (nothing takeable pending) or running the body of a handler of
lower priority, and ends before anything else can happen: the next heap event, the end of the
run and, inside a lower-priority body, that body's next checkpoint (a deferred write or its
end, pushed back by the EXTI time spent before it). Cortex-M4 timing is the same in both
cases (preemption entry 12, exit 10 back to the preempted body, pop preemption and
tail-chains as from sleep); inside a body the preempted handler's progress is stretched by
each period and the trace shows PREEMPT/RESUME instead of SLEEP. Edges that meet a lower
handler's entry, exit or tail-chain, or a heap event that pends an interrupt, are left to the
scalar kernel. Heap events between the periods (a DMA flag, an idle-line check that finds
the line busy) are run in place when they pend nothing, so they do not end the pass.

**Costs.** Handler costs depend on what the handler reads, which depends on when it starts,
so the plan guesses each cost (each line's last cost), reads ``IDR`` at every planned start,
and checks the costs the firmware's batch form returns; on a mismatch it re-plans with the
returned costs (causality makes this converge to the unique schedule) or serves the
consistent prefix. A batch object with the prefix extension (:class:`ExtiBatchPrefix`) is
evaluated once per plan and advanced to each pass's end just before any other handler (or
deferred write) runs; a plain :class:`ExtiBatchHandler` runs once per pass.

Preconditions (else the scalar kernel runs): every edge served is on a dedicated EXTI vector
(lines 0..4) whose handler has a batch form, all these vectors are enabled and share one
priority and one batch object, no mask (PRIMASK/BASEPRI) stops them, no EXTI pending bit is
set, and the running handler (if any) has a lower priority. The batch form must be
equivalent to calling the scalar handler once per invocation, where the scalar handler clears
its line's ``EXTI_PR`` bit when it starts, reads only ``GPIO IDR`` and its own state, and has
no other side effect (:class:`ExtiBatchHandler`).
"""

from __future__ import annotations

from bisect import bisect_left
from typing import TYPE_CHECKING, Any, Final, Protocol

import numpy as np
from numpy.typing import NDArray

from firmware_model.mcu._core import (
    ENTRY_CYCLES,
    EXIT_CYCLES,
    NEVER,
    Core,
)
from firmware_model.mcu._errors import HandlerError
from firmware_model.mcu._schedule import schedule_one_level
from firmware_model.mcu._trace import TraceKind

if TYPE_CHECKING:
    from firmware_model.mcu._gpio import Exti

I64 = NDArray[np.int64]

_SOLO: Final = ENTRY_CYCLES + EXIT_CYCLES
_PEND: Final = int(TraceKind.PEND)
_LOST: Final = int(TraceKind.LOST)
_START: Final = int(TraceKind.START)
_END: Final = int(TraceKind.END)
_PREEMPT: Final = int(TraceKind.PREEMPT)
_RESUME: Final = int(TraceKind.RESUME)
_SLEEP: Final = int(TraceKind.SLEEP)


class ExtiBatchHandler(Protocol):
    """The vectorised form of one or more EXTI handlers (see the module docstring)."""

    def run_batch(self, irqs: I64, idr: I64, starts: I64) -> I64:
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


class ExtiBatchPrefix(ExtiBatchHandler, Protocol):
    """Optional extension: evaluate a whole plan once, then apply it prefix by prefix.

    The fast path uses it when the batch object has these three methods.
    """

    def speculate(self, irqs: I64, idr: I64, starts: I64) -> I64:
        """Evaluate the invocations in order from the current state *without* applying them;
        keep what :meth:`advance` needs and return each one's cost."""
        ...

    def advance(self, runs: int) -> None:
        """Set the state to the one after the first ``runs`` invocations of the last
        :meth:`speculate` (``runs`` never decreases between two speculations)."""
        ...

    def intact(self, runs: int) -> bool:
        """Whether the state is the one after the first ``runs`` invocations of the last
        :meth:`speculate` (nothing else changed it, or only as those runs would have)."""
        ...


class ExtiBatchPath:
    """The fast path bound to one MCU's core and EXTI (which reads the GPIO for it)."""

    #: Fewest edges worth a pass (fewer go through the scalar kernel). A pass costs a few
    #: microseconds of Python, less than one scalar edge, so one edge is worth it.
    min_edges = 1
    #: Speculation rounds before serving only the consistent prefix of a plan.
    max_rounds = 4
    #: Fewest edges a plan covers; a plan covers ``plan_growth`` times the edges its
    #: predecessor served, so that a plan given up early (a dense overload where other
    #: handlers cut the passes short, a handler that keeps changing the decoder) costs in
    #: proportion to what it served, never a whole window's schedule.
    min_plan_edges = 64
    plan_growth = 2

    def __init__(self, core: Core, exti: Exti) -> None:
        self._core = core
        self._exti = exti
        self._guess = np.ones(16, np.int64)  # each line's last cost
        self._vectors = exti.line_vectors
        self._line_exc = np.asarray(self._vectors, np.int64)
        self._table_version = -1
        self._table: tuple[NDArray[np.bool_], Any, int] = (np.zeros(16, bool), None, -1)
        self._plan: _Plan | None = None
        # Corrected cost guesses for trigger edges from an absolute index on (a failed check).
        self._carry: tuple[int, I64] | None = None
        self._fails = 0
        self._verify = False  # handler code ran since the batch object was last advanced
        self._prefix_type: type | None = None
        self._retired: list[tuple[_Plan, list[tuple[int, int]]]] = []
        self._prefix = False
        self._plan_edges = self.min_plan_edges  # edges the next plan covers at most
        core.add_lazy(self._sync)
        core.halt_hooks.append(self._apply)
        #: Edges served by the fast path, passes that served them, plans given up.
        self.edges = 0
        self.windows = 0
        self.fallbacks = 0

    # ------------------------------------------------------------- configuration
    def _build_table(self) -> tuple[NDArray[np.bool_], Any, int]:
        """Which lines can be batched now, their common batch object and priority (kept until
        the NVIC configuration changes: ``Core.version``)."""
        core = self._core
        ok = np.zeros(16, bool)
        obj = None
        prio = -1
        for line in range(5):
            vector = core.batch_vector(self._vectors[line])
            if vector is None:
                continue
            if obj is None:
                obj, prio = vector
            if vector[0] is not obj or vector[1] != prio:
                continue
            ok[line] = True
        if obj is not None and type(obj) is not self._prefix_type:
            self._prefix_type = type(obj)
            self._prefix = all(
                callable(getattr(obj, name, None)) for name in ("speculate", "advance", "intact")
            )
        return ok, obj, prio

    # ---------------------------------------------------------------------- pass
    def run(self, heap_next: int, until: int) -> bool:
        """Serve trigger edges from the next one on; False if the scalar kernel must.

        Called by the run loop when the next event is a trigger edge and the NVIC decision is
        made (nothing takeable is pending), with the CPU asleep or in a handler's body.
        """
        exti = self._exti
        if exti.pr:
            return False
        core = self._core
        if core.version != self._table_version:
            self._table = self._build_table()
            self._table_version = core.version
        ok, obj, prio = self._table
        if obj is None:
            return False
        frame = core.running()  # (exception, priority) of the body served in, or None
        if frame is None:
            if not core.may_batch():
                return False
        elif frame[1] <= prio:
            return False
        key = (core.version, exti.rebuilds)
        th = heap_next
        progress = False
        min_edges = self.min_edges
        while True:
            ptr = exti.cursor
            plan = self._plan
            if (
                plan is None
                or plan.key != key
                or ptr - plan.base != plan.cur_k
                or plan.cur_p >= plan.limit_p
                or (plan.prefix and not self._speculation_holds(plan, obj))
            ):
                plan = self._plan_for(ptr, ok, obj)
                if plan is None:
                    return progress
            p = plan.cur_p
            k = plan.cur_k
            limit = th if th < until else until
            if plan.cap < limit:
                limit = plan.cap
            pb = bisect_left(plan.pe_v, limit)  # periods that end before the limit
            if frame is not None:
                # ... and start before the body's checkpoint, pushed back by the periods.
                pc = bisect_left(plan.f_v, core.body_checkpoint - plan.cur_cd)
                if pc < pb:
                    pb = pc
            if pb > plan.limit_p:
                pb = plan.limit_p
            if pb > p:
                b = plan.ps_v[pb]
                if b - k >= min_edges:
                    if not self._serve(plan, pb, b, obj, frame):
                        if self._fails > self.max_rounds:
                            self.fallbacks += 1
                            self._fails = 0
                            return progress
                        continue  # re-planned with the costs the batch form returned
                    progress = True
            # Run the next heap event in place if it comes before the next edge.
            if th >= until:
                return progress
            nxt = exti.next_cycle
            if nxt <= th or nxt >= until:
                return progress
            if frame is not None and core.body_checkpoint <= th:
                return progress
            progress = True
            if not core.run_events_at(th):  # halted, or the CPU left its phase
                return True
            if (core.version, exti.rebuilds) != key or exti.pr:
                return True
            th = core.next_event_cycle()

    def _speculation_holds(self, plan: _Plan, obj: Any) -> bool:
        """Whether the speculation of a prefix plan still describes the batch object (handler
        code that ran since it was last advanced may have changed it)."""
        if not plan.spec_ok:
            return False
        if self._verify:
            if plan.cur_ia != plan.served or not obj.intact(plan.served - plan.spec_base):
                return False
            self._verify = False  # handler code ran, but left the batch object as it was
        return True

    def _serve(self, plan: _Plan, pb: int, b: int, obj: Any, frame: tuple[int, int] | None) -> bool:
        """Serve periods ``cur_p .. pb-1`` of ``plan`` (edges up to ``b``); False if the
        batch form disagreed with the plan's costs."""
        a = plan.cur_k
        ia = plan.cur_ia
        ib = plan.inv_before_v[pb]
        if plan.prefix:
            plan.served = ib  # applied to the batch object before other code runs (_sync)
        elif ib > ia:
            snapshot = obj.save()
            costs = np.asarray(
                obj.run_batch(plan.inv_irq[ia:ib], plan.inv_idr[ia:ib], plan.inv_start[ia:ib]),
                dtype=np.int64,
            )
            expect = plan.inv_cost[ia:ib]
            if costs.shape != expect.shape:
                raise HandlerError("batch handler returned bad costs: expected one per run")
            if not np.array_equal(costs, expect):
                obj.restore(snapshot)
                if costs.min() < 1:
                    raise HandlerError("batch handler returned a cost below 1 cycle")
                guess = plan.guess[a:].copy()
                guess[plan.inv_edge[ia:ib] - a] = costs
                self._carry = (plan.base + a, guess)
                self._remember(plan.lines[plan.inv_edge[ia:ib]], costs)
                self._drop_plan()
                self._fails += 1
                return False
        self._fails = 0
        core = self._core
        exti = self._exti
        p = plan.cur_p
        ranges = plan.ranges
        if ranges and ranges[-1][1] == a:
            ranges[-1] = (ranges[-1][0], b)
        else:
            ranges.append((a, b))
        n = b - a
        core.events += n
        self.edges += n
        self.windows += 1
        cd = plan.cumdur_v[pb]
        dur = cd - plan.cur_cd
        if core.trace is not None:
            self._trace(plan, p, pb, a, b, ia, ib, frame)
        if frame is None:
            core.served_asleep(dur)
        else:
            core.served_in_body(plan.pe_v[pb - 1], dur)
        plan.cur_p, plan.cur_k, plan.cur_ia, plan.cur_cd = pb, b, ib, cd
        exti.seek(plan.base + b)
        return True

    def _sync(self, _t: int) -> None:
        """Lazy hook (before every handler start and deferred write, after every run):
        bring the batch object up to the served edges; it may change before the next pass."""
        self._apply()
        self._verify = True

    def _apply(self) -> None:
        """Apply the served runs not yet applied to the batch object (also at a halt)."""
        plan = self._plan
        if plan is not None and plan.applied < plan.served:
            plan.obj.advance(plan.served - plan.spec_base)
            plan.applied = plan.served

    # ---------------------------------------------------------------------- plans
    def _plan_for(self, ptr: int, ok: NDArray[np.bool_], obj: Any) -> _Plan | None:
        """The plan whose busy period starts at trigger edge ``ptr``: the current one while it
        stays valid (same edges, configuration, a period boundary at ``ptr``), else a new one
        for every buffered edge from ``ptr`` on."""
        core = self._core
        exti = self._exti
        key = (core.version, exti.rebuilds)
        plan = self._plan
        if plan is not None and plan.key == key and plan.obj is obj:
            k = ptr - plan.base
            if 0 <= k < plan.r.size:
                p = bisect_left(plan.ps_v, k)
                if plan.ps_v[p] == k and p < plan.limit_p:
                    plan.seek(p)
                    if not plan.prefix:
                        return plan
                    ia = plan.cur_ia
                    if self._verify and plan.spec_ok:
                        # Handler code ran since the batch object was last advanced: it may
                        # have changed it, or served edges the scalar way.
                        self._verify = False
                        if obj.intact(ia - plan.spec_base):
                            plan.served = plan.applied = ia
                        else:
                            plan.spec_ok = False
                    if plan.spec_ok and ia == plan.served:
                        return plan
                    if self._respeculate(plan, p, obj):
                        return plan
        self._drop_plan()
        return self._new_plan(ptr, ok, obj)

    def _drop_plan(self) -> None:
        plan = self._plan
        if plan is not None:
            if plan.applied < plan.served:
                self._sync(0)
            self._plan_edges = max(self.min_plan_edges, self.plan_growth * plan.cur_k)
            self._retire(plan)
        self._plan = None

    def _new_plan(self, ptr: int, ok: NDArray[np.bool_], obj: Any) -> _Plan | None:
        exti = self._exti
        r, lines = exti.triggers(ptr)
        if r.size < self.min_edges:
            return None
        cap = NEVER
        good = ok[lines]
        if not good.all():
            bad = int(np.argmin(good))
            if bad < self.min_edges:
                return None
            cap = int(r[bad])
            r, lines = r[:bad], lines[:bad]
        if r.size > self._plan_edges:
            m = self._plan_edges  # periods ending after the first edge left out are not served
            cap = int(r[m])
            r, lines = r[:m], lines[:m]
        exc = self._line_exc[lines]
        carry = self._carry
        self._carry = None
        if carry is not None and carry[0] == ptr and carry[1].size >= r.size:
            guess = carry[1][: r.size]
        else:
            guess = self._guess[lines]
        key = (self._core.version, exti.rebuilds)
        prefix = self._prefix
        for rnd in range(self.max_rounds):
            plan = _Plan(key, ptr, cap, r, lines, exc, guess, obj, prefix)
            plan.inv_idr = self._exti.idr_read_by(ptr + plan.inv_edge, plan.inv_start)
            if not prefix:
                break
            costs = self._speculate(plan, 0, obj)
            expect = plan.inv_cost
            if np.array_equal(costs, expect):
                plan.spec_ok = True
                if rnd:
                    self._remember(lines[plan.inv_edge], costs)
                break
            wrong = int(np.argmax(costs != expect))
            if rnd == self.max_rounds - 1:
                # Serve the consistent prefix: every period before the first wrong guess.
                plan.spec_ok = True
                edge = int(plan.inv_edge[wrong])
                plan.limit_p = int(plan.ps.searchsorted(edge, "right")) - 1
                fixed = guess.copy()
                fixed[plan.inv_edge] = costs
                self._carry = (ptr + int(plan.ps[plan.limit_p]), fixed[plan.ps[plan.limit_p] :])
                self._remember(lines[plan.inv_edge], costs)
                if plan.limit_p == 0:
                    self.fallbacks += 1
                    self._plan = plan
                    return None
                break
            guess = guess.copy()
            guess[plan.inv_edge] = costs
        self._plan = plan
        return plan

    def _speculate(self, plan: _Plan, ia: int, obj: Any) -> I64:
        costs = np.asarray(
            obj.speculate(plan.inv_irq[ia:], plan.inv_idr[ia:], plan.inv_start[ia:]),
            dtype=np.int64,
        )
        if costs.shape != plan.inv_start[ia:].shape:
            raise HandlerError("batch handler returned bad costs: expected one per run")
        if costs.size and costs.min() < 1:
            raise HandlerError("batch handler returned a cost below 1 cycle")
        self._verify = False
        plan.spec_base = plan.served = plan.applied = ia
        return costs

    def _respeculate(self, plan: _Plan, p: int, obj: Any) -> bool:
        """Evaluate the rest of ``plan`` from the batch object's state as it is now (other
        code changed it); False if the costs no longer fit the plan's schedule."""
        ia = int(plan.inv_before[p])
        costs = self._speculate(plan, ia, obj)
        expect = plan.inv_cost[ia:]
        if np.array_equal(costs, expect):
            plan.spec_ok = True
            return True
        plan.spec_ok = False
        a = int(plan.ps[p])
        guess = plan.guess[a:].copy()
        guess[plan.inv_edge[ia:] - a] = costs
        self._carry = (plan.base + a, guess)
        return False

    def _remember(self, lines: I64, costs: I64) -> None:
        """Each line's last cost becomes its next guess."""
        if not lines.size:
            return
        rev = lines[::-1]
        uniq, first = np.unique(rev, return_index=True)
        self._guess[uniq] = costs[::-1][first]

    # ----------------------------------------------------------------- statistics
    def _retire(self, plan: _Plan) -> None:
        """Keep the served part of ``plan`` for the statistics (folded in bulk)."""
        if plan.ranges:
            self._retired.append((plan, plan.ranges))
            plan.ranges = []
            if len(self._retired) >= 32:
                self._fold()

    def flush(self) -> None:
        """Fold the deferred statistics of served edges into the MCU's counters."""
        plan = self._plan
        if plan is not None:
            self._retire(plan)
        self._fold()

    def _fold(self) -> None:
        """Statistics of the served edges of the retired plans, per edge: every handled edge
        is one run; solo runs have latency 12 and overhead 12 + 10, so only the clustered
        edges (few) are looked at one by one."""
        items = self._retired
        if not items:
            return
        self._retired = []
        lines_l: list[I64] = []
        cost_l: list[I64] = []
        cl_l: list[tuple[I64, NDArray[np.bool_], I64, I64, I64]] = []
        for plan, ranges in items:
            for a, b in ranges:
                lines_l.append(plan.lines[a:b])
                cost_l.append(plan.guess[a:b])
            sched = plan.sched
            if sched.lost is not None:
                c = _served_of(sched.clustered_edges, ranges)
                cl_l.append(
                    (
                        plan.lines[c],
                        sched.lost[c],
                        plan.guess[c],
                        sched.start[c] - plan.r[c],
                        sched.ovh_in[c] + sched.ovh_out[c],
                    )
                )
        ls = np.concatenate(lines_l)
        count = np.bincount(ls, minlength=16)  # requests (lost ones taken off below)
        body = np.bincount(ls, weights=np.concatenate(cost_l), minlength=16)
        lat_sum = count * ENTRY_CYCLES
        ovh_sum = count * _SOLO
        lo = np.where(count > 0, ENTRY_CYCLES, NEVER)
        hi = np.where(count > 0, ENTRY_CYCLES, -1)
        n_lost = None
        if cl_l:
            lc = np.concatenate([x[0] for x in cl_l])
            lost = np.concatenate([x[1] for x in cl_l])
            if lost.any():
                n_lost = np.bincount(lc[lost], minlength=16)
                count -= n_lost
                cost = np.concatenate([x[2] for x in cl_l])
                body -= np.bincount(lc[lost], weights=cost[lost], minlength=16)
            run = ~lost
            lat = np.concatenate([x[3] for x in cl_l])[run]
            ovh = np.concatenate([x[4] for x in cl_l])[run]
            lc = lc[run]
            n_cl = np.bincount(lc, minlength=16)
            solo = count - n_cl  # handled runs outside clusters: latency 12, overhead 22
            lat_sum = solo * ENTRY_CYCLES + np.bincount(lc, weights=lat, minlength=16)
            ovh_sum = solo * _SOLO + np.bincount(lc, weights=ovh, minlength=16)
            lo = np.where(solo > 0, ENTRY_CYCLES, NEVER)
            hi = np.where(solo > 0, ENTRY_CYCLES, -1)
            np.minimum.at(lo, lc, lat)
            np.maximum.at(hi, lc, lat)
        core = self._core
        line_exc = self._vectors
        for line in np.flatnonzero(count).tolist():
            core.add_batch_stats(
                line_exc[line],
                int(count[line]),
                int(lat_sum[line]),
                int(lo[line]),
                int(hi[line]),
                int(body[line]),
                int(ovh_sum[line]),
            )
        lost_l = [0] * 16 if n_lost is None else [int(v) for v in n_lost.tolist()]
        self._exti.count_served([int(v) for v in count.tolist()], lost_l)

    def _trace(
        self,
        plan: _Plan,
        p: int,
        pb: int,
        a: int,
        b: int,
        ia: int,
        ib: int,
        frame: tuple[int, int] | None,
    ) -> None:
        """Trace records in the kernel's order: CPU transition, inputs, NVIC decision."""
        lost = plan.sched.lost
        r = plan.r
        recs: list[tuple[int, int, int, tuple[int, int, int]]] = []
        for i in range(a, b):
            c = int(r[i])
            if lost is not None and lost[i]:
                recs.append((c, 1, i, (c, _LOST, int(plan.lines[i]))))
            else:
                recs.append((c, 1, i, (c, _PEND, int(plan.exc[i]) - 16)))
        for j in range(ia, ib):
            s = int(plan.inv_start[j])
            irq = int(plan.inv_irq[j])
            e = s + int(plan.inv_cost[j])
            recs.append((s, 0, 0, (s, _START, irq)))
            recs.append((e, 0, 0, (e, _END, irq)))
        for q in range(p, pb):
            f = int(plan.pe[q])
            if frame is None:
                recs.append((f, 0, 0, (f, _SLEEP, 0)))
            else:
                c = int(r[plan.ps[q]])
                recs.append((c, 2, 0, (c, _PREEMPT, frame[0] - 16)))
                recs.append((f, 0, 0, (f, _RESUME, frame[0] - 16)))
        recs.sort(key=lambda x: (x[0], x[1], x[2]))
        assert self._core.trace is not None
        self._core.trace.extend(rec for *_k, rec in recs)


def _served_of(edges: I64, ranges: list[tuple[int, int]]) -> I64:
    """The ``edges`` (sorted indices) that lie in one of the served ``ranges`` (disjoint, in
    order: edges ``a .. b-1`` of each ``(a, b)``)."""
    if len(ranges) == 1:
        a, b = ranges[0]
        return edges[int(edges.searchsorted(a)) : int(edges.searchsorted(b))]
    bounds = np.array(ranges, np.int64)
    k = bounds[:, 0].searchsorted(edges, "right") - 1  # the last range starting at or before
    inside = (k >= 0) & (edges < bounds[np.maximum(k, 0), 1])
    return edges[inside]


class _Plan:
    """The schedule of the buffered trigger edges from ``base`` on, period by period.

    Per edge (relative index): request ``r``, line, exception, cost guess, schedule. Per busy
    period: first edge ``ps`` (plus a sentinel), end ``pe``, durations summed before it
    ``cumdur``, and ``f = r[ps] - cumdur``: the period's start in the time of a preempted
    body (non-decreasing, for finding where a stretched checkpoint falls). Per invocation (in
    start order): edge, start, IRQ, IDR read, cost; ``inv_before[p]``: invocations before
    period ``p``.
    """

    __slots__ = (
        "applied",
        "base",
        "cap",
        "cumdur",
        "cumdur_v",
        "cur_cd",
        "cur_ia",
        "cur_k",
        "cur_p",
        "exc",
        "f",
        "f_v",
        "guess",
        "inv_before",
        "inv_before_v",
        "inv_cost",
        "inv_edge",
        "inv_idr",
        "inv_irq",
        "inv_start",
        "key",
        "limit_p",
        "lines",
        "obj",
        "pe",
        "pe_v",
        "prefix",
        "ps",
        "ps_v",
        "r",
        "ranges",
        "sched",
        "served",
        "spec_base",
        "spec_ok",
    )

    def __init__(
        self,
        key: tuple[int, int],
        base: int,
        cap: int,
        r: I64,
        lines: I64,
        exc: I64,
        guess: I64,
        obj: Any,
        prefix: bool,
    ) -> None:
        self.key = key
        self.base = base
        self.cap = cap  # the first edge the fast path cannot serve (a limit for periods)
        self.r = r
        self.lines = lines
        self.exc = exc
        self.guess = guess
        self.obj = obj
        self.prefix = prefix
        sched = schedule_one_level(r, exc, guess)
        self.sched = sched
        n = r.size
        pend = sched.period_end
        lost = sched.lost
        if lost is None:
            ps = np.arange(n + 1, dtype=np.int64)
        else:
            is_start = np.empty(n + 1, bool)
            is_start[0] = is_start[n] = True
            np.greater_equal(r[1:], pend[:-1], out=is_start[1:n])
            ps = np.flatnonzero(is_start)  # with the sentinel n
        first = ps[:-1]
        pr = r[first]
        pe = pend[first]
        cumdur = np.zeros(first.size + 1, np.int64)
        np.cumsum(pe - pr, out=cumdur[1:])
        self.ps = ps
        self.pe = pe
        self.cumdur = cumdur
        self.f = pr - cumdur[:-1]
        if lost is None:
            self.inv_edge = ps[:-1]
            self.inv_before = ps
            self.inv_start = sched.start
            self.inv_irq = exc - 16
            self.inv_cost = guess
        else:
            self._invocations(sched.start, lost, ps, exc, guess)
        self.inv_idr: I64 = self.inv_start
        # The per-period arrays a pass reads a value at a time, as Python ints without a copy
        # (a numpy scalar look-up costs several times more).
        self.ps_v = ps.data
        self.pe_v = pe.data
        self.f_v = self.f.data
        self.cumdur_v = cumdur.data
        self.inv_before_v = self.inv_before.data
        self.limit_p = pe.size  # periods from this index on are not served
        self.ranges: list[tuple[int, int]] = []  # served edges a .. b-1 (relative indices)
        self.spec_ok = False
        self.spec_base = 0  # invocation index the speculation started at
        self.served = 0  # invocations served (absolute index)
        self.applied = 0  # invocations applied to the batch object
        # Where the next pass starts: period, its first edge, runs and durations before it.
        self.cur_p = 0
        self.cur_k = 0
        self.cur_ia = 0
        self.cur_cd = 0

    def _invocations(
        self, start: I64, lost: NDArray[np.bool_], ps: I64, exc: I64, guess: I64
    ) -> None:
        """The invocations of a clustered schedule in start order: every edge but the lost
        ones (the edges' own order unless a tail-chain went by exception number)."""
        gone = np.flatnonzero(lost)
        handled: I64 | None = None  # every edge, in edge order
        if gone.size:
            handled = np.delete(np.arange(lost.size, dtype=np.int64), gone)
            start = start[handled]
        if (start[1:] < start[:-1]).any():  # a tail-chain by exception number
            order = np.argsort(start, kind="stable")
            handled = order if handled is None else handled[order]
            start = start[order]
        if handled is None:
            self.inv_edge = np.arange(lost.size, dtype=np.int64)
            self.inv_irq = exc - 16
            self.inv_cost = guess
        else:
            self.inv_edge = handled
            self.inv_irq = exc[handled] - 16
            self.inv_cost = guess[handled]
        self.inv_before = ps - gone.searchsorted(ps) if gone.size else ps
        self.inv_start = start

    def seek(self, p: int) -> None:
        """Make period ``p`` the next one to serve."""
        self.cur_p = p
        self.cur_k = self.ps_v[p]
        self.cur_ia = self.inv_before_v[p]
        self.cur_cd = self.cumdur_v[p]
