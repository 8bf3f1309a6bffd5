"""The exact schedule of EXTI requests at one priority level: pure functions of the requests.

The Cortex-M4 rules of :mod:`firmware_model.mcu._core` for the case the fast path serves (every
request on a dedicated vector of one priority, the CPU asleep or in a lower-priority body
before the first): entry 12 cycles, exit 10, tail-chain 6, pop preemption 6 after the request,
no preemption or late arrival among equals (lowest exception number first), and an edge lost
when its line's request is still pending. A request whose handler ends before the next one
is *solo* (start = request + 12, vectorised); two requests whose busy period is over before the
third have a closed form (vectorised); longer clusters are replayed one event at a time.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from firmware_model.mcu._core import ENTRY_CYCLES, EXIT_CYCLES, NEVER, TAIL_CHAIN_CYCLES

I64 = NDArray[np.int64]


class Schedule:
    """The exact schedule of EXTI requests at one priority level, the CPU idle before the
    first. ``lost``, ``ovh_in`` and ``ovh_out`` are None when every request was solo (latency
    12, overhead 12 + 10, no edge lost)."""

    __slots__ = ("clustered", "clustered_edges", "lost", "ovh_in", "ovh_out", "period_end", "start")

    def __init__(self, start: I64) -> None:
        self.start = start
        self.lost: NDArray[np.bool_] | None = None
        self.ovh_in: I64 = start
        self.ovh_out: I64 = start
        self.period_end = start  # cycle each request's busy period ends (CPU asleep again)
        self.clustered = False
        #: Requests in clusters (the only ones whose latency, overhead or loss is not solo).
        self.clustered_edges: I64 = np.zeros(0, np.int64)


def schedule_one_level(r: I64, exc: I64, cost: I64) -> Schedule:
    """The exact schedule of requests ``r`` (cycles, non-decreasing) of exceptions ``exc`` that
    share one priority, with body costs ``cost``, the CPU asleep before the first (a pure
    function of its arguments)."""
    s = Schedule(r + ENTRY_CYCLES)
    busy_end = s.start + cost
    busy_end += EXIT_CYCLES
    inter = np.flatnonzero(r[1:] < busy_end[:-1])
    s.period_end = busy_end
    if inter.size == 0:
        return s
    n = r.size
    s.clustered = True
    s.lost = np.zeros(n, bool)
    s.ovh_in = np.full(n, ENTRY_CYCLES, np.int64)
    s.ovh_out = np.full(n, EXIT_CYCLES, np.int64)
    # Heads of runs of overlapping requests. Most clusters are two requests whose busy period
    # is over before the third: closed form (vectorised). Any other goes through the replay.
    head = inter
    if inter.size > 1:
        head = inter[np.concatenate(([True], inter[1:] != inter[:-1] + 1))]
    k2 = head + 1
    r1 = r[head]
    r2 = r[k2]
    s1 = s.start[head]
    b1 = s1 + cost[head]  # first body ends
    lost2 = (exc[k2] == exc[head]) & (r2 < s1)  # same line while its pending bit is set
    chained = r2 <= b1  # arrives before the body ends: tail-chain 6 cycles after it
    s2 = np.where(chained, b1 + TAIL_CHAIN_CYCLES, r2 + TAIL_CHAIN_CYCLES)  # or pop preemption
    f = np.where(lost2, busy_end[head], s2 + cost[k2] + EXIT_CYCLES)
    k3 = head + 2
    third = np.full(head.size, NEVER, np.int64)
    has3 = k3 < n
    third[has3] = r[k3[has3]]
    pair = (r2 > r1) & (third >= f)
    period_end = busy_end
    replayed: list[I64] = []
    covered = np.zeros(n, bool)
    covered[head[pair]] = True
    covered[k2[pair]] = True
    if not covered[inter].all():
        # Replay every other cluster. A pair inside a replayed cluster (its head was not where
        # the CPU went back to sleep) is not a pair after all.
        heads = head[pair].tolist()
        is_pair = set(heads)
        valid: list[int] = []
        free = 0
        for k in inter.tolist():
            if k < free:
                continue
            if k in is_pair:
                valid.append(k)
                free = k + 2
                continue
            j, end = _replay_from(k, r, exc, cost, s)
            period_end[k:j] = end
            replayed.append(np.arange(k, j, dtype=np.int64))
            free = j
        pair = np.zeros(head.size, bool)
        pair[np.searchsorted(head, valid)] = True
    ph = head[pair]
    pk = k2[pair]
    pf = f[pair]
    period_end[ph] = pf
    period_end[pk] = pf
    pl = lost2[pair]
    s.lost[pk[pl]] = True
    run2 = ~pl
    ph, pk = ph[run2], pk[run2]
    s.start[pk] = s2[pair][run2]
    s.ovh_in[pk] = TAIL_CHAIN_CYCLES
    ch = chained[pair][run2]
    s.ovh_out[ph] = np.where(ch, 0, r2[pair][run2] - b1[pair][run2])
    cl = np.concatenate((head[pair], k2[pair], *replayed))
    cl.sort()
    s.clustered_edges = cl
    return s


#: Requests converted to Python lists for a replay at first (a cluster is a few requests; the
#: window grows when a busy period runs past it).
REPLAY_WINDOW = 32


def _replay_from(k: int, r: I64, exc: I64, cost: I64, s: Schedule) -> tuple[int, int]:
    """:func:`replay_busy_period` from request ``k`` over a window of the arrays as lists
    (converting whole arrays per replayed cluster would cost more than the replays)."""
    n = r.size
    width = REPLAY_WINDOW
    while True:
        stop = min(n, k + width)
        out = replay_busy_period(
            k, r[k:stop].tolist(), exc[k:stop].tolist(), cost[k:stop].tolist(), s, k, stop == n
        )
        if out is not None:
            return out
        width *= 4


def replay_busy_period(
    k: int,
    r: list[int],
    exc: list[int],
    cost: list[int],
    s: Schedule,
    base: int = 0,
    complete: bool = True,
) -> tuple[int, int] | None:
    """Replay the busy period that starts at request ``k`` (CPU asleep) with the kernel's rules
    for one priority level, filling ``s``; returns (first request after it, the cycle the CPU
    sleeps again).

    ``r``, ``exc`` and ``cost`` hold requests ``base`` on (the first ``len(r)`` of them; all
    the rest when ``complete``); None when the period reaches past the end of an incomplete
    window (what was filled in is filled in again by a replay over a longer one).
    """
    idle, entry, body, exit_, decide = 0, 1, 2, 3, 4
    end = base + len(r)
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
        if i < end:
            t_in = r[i - base]
        elif complete:
            t_in = NEVER
        else:
            return None  # the next request lies beyond the window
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
                cpu_next = t + cost[j - base]
            elif phase == body:
                phase = decide
                cpu_next = NEVER
            else:  # exit completes: back to sleep
                ovh_out[cur] += t - phase_start
                return i, t
        # 2. the inputs of this cycle
        while i < end and r[i - base] == t:
            e = exc[i - base]
            if e in pend:
                lost[i] = True
            else:
                pend[e] = i
            i += 1
        if i == end and not complete:
            return None  # the request after the window may come at this cycle too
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
