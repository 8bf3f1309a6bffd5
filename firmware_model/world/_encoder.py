"""Quadrature encoder: A/B edges at integer cycles from the shaft position, vectorised.

The shaft position ``q`` is in counts (edges, x4). One quadrature cycle spans four counts; going
up (positive travel with normal wiring) its edges are A rise, B rise, A fall, B fall at positions
``0, 1 + p, 2 + 4 d_a, 3 + p + 4 d_b`` within the cycle (``p`` = B phase error in counts, ``d``
the duty errors), so A leads B and the levels (A, B) step 10 -> 11 -> 01 -> 00. Both lines are
low at cycle 0. Between two physics-step boundaries the position is linear in time, so the edge
times come from a linear interpolation; each edge is then delayed by a uniform random
0..jitter, kept strictly after the previous edge of the same wheel, and may bounce (a short
pulse back to the old level and again, on the same line, that a digital filter rejects).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from firmware_model.world._profile import EncoderErrors

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
U8 = npt.NDArray[np.uint8]

#: (A, B) levels of the four states of a quadrature cycle, state = threshold index mod 4.
_LEVEL_A = np.array([1, 1, 0, 0], dtype=np.uint8)
_LEVEL_B = np.array([0, 1, 1, 0], dtype=np.uint8)


def _edge_tables() -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8]]:
    """The line (0 A, 1 B) and new level of an edge crossing threshold ``t`` (mod 4) upward
    or downward, indexed by ``2 * (t mod 4) + up``: the state entered is ``t`` going up and
    ``t - 1`` going down; threshold 0 and 2 switch A, 1 and 3 switch B."""
    line, level = np.zeros(8, np.uint8), np.zeros(8, np.uint8)
    for t in range(4):
        for up in (0, 1):
            state = t if up else (t - 1) & 3
            line[2 * t + up] = t & 1
            level[2 * t + up] = (_LEVEL_B if t & 1 else _LEVEL_A)[state]
    return line, level


_EDGE_LINE, _EDGE_LEVEL = _edge_tables()


@dataclass
class Edges:
    """Edges of one wheel, in time order (strictly increasing cycles)."""

    cycle: I64
    line: U8  # 0 = A, 1 = B (add the wheel's line base)
    level: U8
    glitch: npt.NDArray[np.bool_]


def thresholds(err: EncoderErrors) -> F64:
    """Positions (counts) of the four edges within one quadrature cycle."""
    p = err.phase_error_deg / 90.0
    return np.array([0.0, 1.0 + p, 2.0 + 4.0 * err.duty_error_a, 3.0 + p + 4.0 * err.duty_error_b])


def initial_position_range(err: EncoderErrors) -> tuple[float, float]:
    """Range [lo, hi) of shaft positions (counts) where both lines are low."""
    return float(thresholds(err)[3]) - 4.0, 0.0


class Encoder:
    """Edge generator of one encoder, carrying its state between batches.

    Args:
        errors: the profile's encoder errors.
        q0_counts: shaft position at cycle 0 (in the both-low state).
        clock_hz: MCU clock (Hz).
        rng: per-edge random stream (jitter and bounce).
    """

    def __init__(
        self, errors: EncoderErrors, q0_counts: float, clock_hz: int, rng: np.random.Generator
    ) -> None:
        self.err = errors
        self.b = thresholds(errors)
        self.q_prev = q0_counts
        self.n_prev = int(self._index(np.array([q0_counts]))[0])
        self.last_cycle = -1
        self.rng = rng
        self.jitter_cycles = errors.jitter_ns * 1e-9 * clock_hz
        self.delay_cycles = errors.glitch_delay_ns * 1e-9 * clock_hz
        self.width_cycles = (
            errors.glitch_width_ns[0] * 1e-9 * clock_hz,
            errors.glitch_width_ns[1] * 1e-9 * clock_hz,
        )

    def _index(self, q: F64) -> I64:
        """Index of the last threshold at or below each position."""
        cyc = np.floor(q / 4.0)
        r = q - 4.0 * cyc
        j = np.searchsorted(self.b, r, side="right") - 1
        return (4 * cyc.astype(np.int64) + j).astype(np.int64)

    def edges(self, q: F64, first_step_cycle: int, step_cycles: int) -> Edges:
        """Edges while the shaft goes through positions ``q`` at successive step ends.

        Args:
            q: shaft position (counts) at the end of each step.
            first_step_cycle: cycle at which the first of these steps starts.
            step_cycles: length of one physics step in cycles.
        """
        n_all = np.concatenate(([self.n_prev], self._index(q)))
        q_all = np.concatenate(([self.q_prev], q))
        dn = np.diff(n_all)
        cnt = np.abs(dn)
        total = int(cnt.sum())
        if q.size:
            self.q_prev = float(q[-1])
            self.n_prev = int(n_all[-1])
        if total == 0:
            return Edges(
                np.zeros(0, np.int64),
                np.zeros(0, np.uint8),
                np.zeros(0, np.uint8),
                np.zeros(0, bool),
            )
        step = np.repeat(np.arange(q.size), cnt)
        j = np.arange(total) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        up = dn[step] > 0
        n0 = n_all[:-1][step]
        thr = np.where(up, n0 + 1 + j, n0 - j)
        t4 = thr & 3  # thr % 4 (floor, any sign)
        pos = 4.0 * (thr >> 2) + self.b[t4]
        qa, qb = q_all[:-1][step], q_all[1:][step]
        frac = np.clip((pos - qa) / (qb - qa), 0.0, 1.0)
        step_start = first_step_cycle + step.astype(np.int64) * step_cycles
        u = self.rng.random((total, 4))
        cycle = step_start + np.floor(frac * step_cycles + u[:, 0] * self.jitter_cycles).astype(
            np.int64
        )
        # Strictly after the previous edge of this wheel: t_i >= t_{i-1} + 1.
        idx = np.arange(total + 1, dtype=np.int64)
        cycle = (np.maximum.accumulate(np.concatenate(([self.last_cycle], cycle)) - idx) + idx)[1:]
        self.last_cycle = int(cycle[-1])
        kind = 2 * t4 + up
        is_b = _EDGE_LINE[kind]
        level = _EDGE_LEVEL[kind]
        glitch = np.zeros(total, dtype=bool)
        edges = Edges(cycle, is_b, level, glitch)
        if self.err.glitch_prob > 0.0:
            edges = self._bounce(edges, u, step, step_start + step_cycles)
        return edges

    def _bounce(self, e: Edges, u: F64, step: npt.NDArray[np.int64], step_end: I64) -> Edges:
        """Add bounce pulses after some edges, each ending before the next edge of the wheel
        in the same step and before the step's end (so batches never interact)."""
        n = e.cycle.size
        same_step_next = np.concatenate((step[1:] == step[:-1], [False]))
        nxt = np.concatenate((e.cycle[1:], [0]))
        limit = np.where(same_step_next, nxt, step_end)
        delay = 1 + np.floor(u[:, 2] * self.delay_cycles).astype(np.int64)
        lo, hi = self.width_cycles
        width = np.maximum(1, np.floor(lo + u[:, 3] * (hi - lo)).astype(np.int64))
        start = e.cycle + delay
        end = start + width
        pick = (u[:, 1] < self.err.glitch_prob) & (end < limit)
        if not pick.any():
            return e
        k = np.flatnonzero(pick)
        cyc = np.concatenate((e.cycle, start[k], end[k]))
        line = np.concatenate((e.line, e.line[k], e.line[k]))
        level = np.concatenate((e.level, 1 - e.level[k], e.level[k])).astype(np.uint8)
        flag = np.concatenate((e.glitch, np.ones(2 * k.size, dtype=bool)))
        order = np.argsort(cyc, kind="stable")
        assert n + 2 * k.size == order.size
        return Edges(cyc[order], line[order], level[order], flag[order])
