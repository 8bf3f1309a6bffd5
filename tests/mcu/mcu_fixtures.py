"""Shared helpers of the MCU tests: a small quadrature-decoder firmware with a batch form."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from firmware_model.mcu import CostTable, Irq, Mcu, McuConfig

#: Count delta of a quadrature transition, indexed by prev_state * 4 + new_state (A | B << 1):
#: 00 -> 01 -> 11 -> 10 -> 00 (A leads) counts up. 0 for no change, illegal (both) = 0.
QUAD = np.zeros(16, np.int64)
for _p, _n, _d in ((0, 1, 1), (1, 3, 1), (3, 2, 1), (2, 0, 1)):
    QUAD[_p * 4 + _n] = _d
    QUAD[_n * 4 + _p] = -1
ILLEGAL = np.zeros(16, bool)
for _p in range(4):
    ILLEGAL[_p * 4 + (_p ^ 3)] = True

COSTS = CostTable(
    "test_edge",
    edge=(40, "test handler: read IDR, table lookup, store"),
    illegal=(55, "test handler: edge path plus the error counter"),
    same=(30, "test handler: no change seen (the edge was undone before the read)"),
)


class Decoder:
    """Two-axis decoder: X on lines 0/1, Y on lines 2/3; one handler per EXTI line.

    The scalar handlers and :meth:`run_batch` must agree; the tests check that they do.
    """

    def __init__(self, mcu: Mcu, log: bool = False) -> None:
        self.mcu = mcu
        self.state = [0, 0]  # last AB state seen per axis
        self.count = [0, 0]
        self.errors = [0, 0]
        self.log: list[tuple[int, int, int]] | None = [] if log else None

    def handler(self, line: int) -> Any:
        mcu = self.mcu
        axis = line // 2
        shift = 2 * axis

        def on_edge() -> int:
            mcu.exti.pr = 1 << line
            idr = mcu.gpio.idr
            new = (idr >> shift) & 3
            idx = self.state[axis] * 4 + new
            self.state[axis] = new
            if self.log is not None:
                self.log.append((mcu.now, line, idr))
            if ILLEGAL[idx]:
                self.errors[axis] += 1
                return COSTS.illegal
            if new == (idx >> 2):
                return COSTS.same
            self.count[axis] += int(QUAD[idx])
            return COSTS.edge

        return on_edge

    # batch form -------------------------------------------------------------
    def save(self) -> Any:
        return (
            list(self.state),
            list(self.count),
            list(self.errors),
            None if self.log is None else len(self.log),
        )

    def restore(self, snap: Any) -> None:
        self.state, self.count, self.errors = list(snap[0]), list(snap[1]), list(snap[2])
        if self.log is not None:
            del self.log[snap[3] :]

    def run_batch(
        self, irqs: NDArray[np.int64], idr: NDArray[np.int64], starts: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        lines = irqs - Irq.EXTI0
        axis = lines // 2
        costs = np.empty(irqs.size, np.int64)
        for ax in (0, 1):
            sel = np.flatnonzero(axis == ax)
            if not sel.size:
                continue
            new = (idr[sel] >> (2 * ax)) & 3
            prev = np.concatenate(([self.state[ax]], new[:-1]))
            idx = prev * 4 + new
            ill = ILLEGAL[idx]
            same = new == prev
            costs[sel] = np.where(
                ill, int(COSTS.illegal), np.where(same, int(COSTS.same), int(COSTS.edge))
            )
            self.errors[ax] += int(ill.sum())
            self.count[ax] += int(QUAD[idx].sum())
            self.state[ax] = int(new[-1])
        if self.log is not None:
            self.log.extend(zip(starts.tolist(), lines.tolist(), idr.tolist(), strict=True))
        return costs


class PrefixDecoder(Decoder):
    """:class:`Decoder` with the fast path's prefix extension (speculate / advance / intact),
    written as a plain loop over the scalar rules so that it is an independent second form."""

    def __init__(self, mcu: Mcu, log: bool = False) -> None:
        super().__init__(mcu, log)
        self._states: list[tuple[Any, ...]] = []
        self._runs: list[tuple[int, int, int]] = []
        self._at = 0

    def _snap(self) -> tuple[Any, ...]:
        return (tuple(self.state), tuple(self.count), tuple(self.errors))

    def speculate(
        self, irqs: NDArray[np.int64], idr: NDArray[np.int64], starts: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        state, count, errors = list(self.state), list(self.count), list(self.errors)
        states = [self._snap()]
        costs = []
        for irq, value in zip(irqs.tolist(), idr.tolist(), strict=True):
            axis = (irq - Irq.EXTI0) // 2
            new = (value >> (2 * axis)) & 3
            idx = state[axis] * 4 + new
            state[axis] = new
            if ILLEGAL[idx]:
                errors[axis] += 1
                costs.append(int(COSTS.illegal))
            elif new == (idx >> 2):
                costs.append(int(COSTS.same))
            else:
                count[axis] += int(QUAD[idx])
                costs.append(int(COSTS.edge))
            states.append((tuple(state), tuple(count), tuple(errors)))
        self._states = states
        self._runs = list(
            zip(starts.tolist(), (irqs - Irq.EXTI0).tolist(), idr.tolist(), strict=True)
        )
        self._at = 0
        return np.array(costs, np.int64)

    def advance(self, runs: int) -> None:
        st, ct, er = self._states[runs]
        self.state, self.count, self.errors = list(st), list(ct), list(er)
        if self.log is not None:
            self.log.extend(self._runs[self._at : runs])
        self._at = runs

    def intact(self, runs: int) -> bool:
        if self._snap() != self._states[runs]:
            return False
        self._at = runs
        return True


def decoder_mcu(
    *,
    fast: bool = True,
    trace: bool = True,
    priorities: tuple[int, ...] = (1, 1, 1, 1),
    log: bool = True,
    prefix: bool = False,
) -> tuple[Mcu, Decoder]:
    mcu = Mcu(McuConfig(trace=trace, fast=fast))
    dec = PrefixDecoder(mcu, log=log) if prefix else Decoder(mcu, log=log)
    mcu.exti.configure(0b1111, rising=True, falling=True)
    for line in range(4):
        mcu.nvic.set_handler(Irq.EXTI0 + line, dec.handler(line), priorities[line], batch=dec)
    return mcu, dec


def quadrature_edges(
    rng: np.random.Generator, n: int, mean_gap: int, jitter: int, start: int = 100
) -> tuple[NDArray[np.int64], NDArray[np.uint8], NDArray[np.uint8]]:
    """Random walk of two quadrature axes: (cycles, lines, levels) of real edges."""
    gaps = rng.integers(max(1, mean_gap - jitter), mean_gap + jitter + 1, n)
    cycles = start + np.cumsum(gaps)
    axis = rng.integers(0, 2, n)
    step = rng.choice([-1, 1], n)
    lines = np.empty(n, np.uint8)
    levels = np.empty(n, np.uint8)
    pos = [0, 0]
    gray = [0, 1, 3, 2]
    for i in range(n):
        ax = int(axis[i])
        old = gray[pos[ax] % 4]
        pos[ax] += int(step[i])
        new = gray[pos[ax] % 4]
        bit = (old ^ new).bit_length() - 1
        lines[i] = 2 * ax + bit
        levels[i] = (new >> bit) & 1
    return cycles.astype(np.int64), lines, levels


class Sources:
    """Interrupt requests at exact cycles: EXTI lines 0..4 driven by scheduled pin edges.

    Each line's handler clears its pending bit, records its start cycle and returns the cost
    given for the line (or the next cost of a per-run list).
    """

    def __init__(self, mcu: Mcu) -> None:
        self.mcu = mcu
        self.starts: dict[int, list[int]] = {}
        self._level = [0] * 16
        self._edges: list[tuple[int, int, int]] = []
        mcu.exti.configure(0b11111)

    def add(self, line: int, priority: int, cost: int | list[int], action: Any = None) -> int:
        mcu = self.mcu
        irq = int(Irq.EXTI0) + line
        self.starts[irq] = []
        costs = cost if isinstance(cost, list) else None

        def handler() -> int:
            mcu.exti.pr = 1 << line
            self.starts[irq].append(mcu.now)
            if action is not None:
                action()
            if costs is not None:
                return costs.pop(0)
            return cost  # type: ignore[return-value]

        mcu.nvic.set_handler(irq, handler, priority)
        return irq

    def request(self, line: int, cycle: int) -> None:
        """An edge (toggling the pin) on ``line`` at ``cycle``; call :meth:`commit` after."""
        self._level[line] ^= 1
        self._edges.append((cycle, line, self._level[line]))

    def commit(self) -> None:
        self._edges.sort(key=lambda e: e[0])
        cyc, lines, levels = zip(*self._edges, strict=True)
        self.mcu.gpio.schedule_edges(np.array(cyc), np.array(lines), np.array(levels))
        self._edges = []
