"""Sensor inputs on the MCU: encoders by EXTI or by the encoder-mode timers, and the gyro.

**EXTI decoding** (``encoder_mode`` = exti): lines 0..3 interrupt on both edges; each handler
clears its pending bit first, reads GPIOA_IDR and feeds its axis's x4 state machine
(:class:`QuadratureDecoder`). :class:`ExtiEncoders` is also the batch form the MCU's fast path
calls (``run_batch``): it applies the same invocations in one pass and returns the same costs
as the scalar handlers (tested against them).

**Timer decoding** (``encoder_mode`` = timer): TIM2 (X, 16 bits with ARR = 0xFFFF) and TIM3
(Y) count x4 in encoder mode with a digital input filter; the tick reads both CNT registers
back to back (two loads, 2 cycles apart on silicon; the model reads both at the handler's
first cycle) and extends them with :class:`TimerUnwrapper`.

**Gyro** (USART1 at 921 600 baud): by DMA into a 1024-byte circular buffer, drained by the
idle-line interrupt after every frame and by the half/complete-transfer interrupts when a
gyro streams without gaps; or by an RXNE interrupt per byte. Either path feeds the same
:class:`GyroReceiver`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from firmware_model.firmware._board import GYRO_DMA_BYTES, PRIO_EXTI, PRIO_GYRO
from firmware_model.firmware._devcosts import EDGE, GYRO
from firmware_model.firmware._encoder import (
    ILLEGAL,
    QUAD_TABLE,
    QuadratureDecoder,
    TimerUnwrapper,
)
from firmware_model.firmware._gyro import GyroReceiver
from firmware_model.firmware._intmath import wrap_i32
from firmware_model.mcu import (
    CR1_IDLEIE,
    CR1_RE,
    CR1_RXNEIE,
    CR1_UE,
    CR3_DMAR,
    FLAG_HTIF,
    FLAG_TCIF,
    SR_ORE,
    Irq,
    Mcu,
)

_QUAD: Final = np.array(QUAD_TABLE, np.int64)
_MOVE: Final = np.where(_QUAD == ILLEGAL, 0, _QUAD)
_IS_ILLEGAL: Final = _QUAD == ILLEGAL
_IS_STILL: Final = _QUAD == 0
#: Pin bits (A at bit 0, B at bit 1 of the axis) -> AB state A << 1 | B.
_AB_LIST: Final = [0, 2, 1, 3]
_AB_OF: Final = np.array(_AB_LIST, np.int64)
_LEGAL: Final = int(EDGE.legal)
_ILLEGAL: Final = int(EDGE.illegal)
_GYRO_IDLE: Final = int(GYRO.idle)
_GYRO_DMA: Final = int(GYRO.dma)
#: Up to this many invocations a plain loop is faster than numpy (measured).
_SMALL_BATCH: Final = 160

#: One axis's speculated runs (:meth:`ExtiEncoders.speculate`): memoryviews of int64 arrays
#: (an element read is a plain int, where a numpy scalar read costs a method call and a
#: conversion) of its AB state before the first and after each of its runs, the running sum
#: of its count steps (0 first), the running illegal and still counts when there are any;
#: then the decoder's count, illegal and still counters at the plan's start.
_AxisSpec = tuple[memoryview, memoryview, tuple[memoryview, memoryview] | None, int, int, int]


def ab_of(idr: int, axis: int) -> int:
    """The AB state ``A << 1 | B`` of ``axis`` (0 = X on pins 0/1, 1 = Y on pins 2/3)."""
    v = idr >> (2 * axis)
    return (v & 1) << 1 | (v >> 1) & 1


class ExtiEncoders:
    """Both encoders decoded by EXTI interrupts: scalar handlers and their batch form.

    Args:
        mcu: the MCU; the decoders start from the pins as they are now.
    """

    def __init__(self, mcu: Mcu) -> None:
        self._mcu = mcu
        idr = mcu.gpio.idr
        self._decs = (QuadratureDecoder(ab_of(idr, 0)), QuadratureDecoder(ab_of(idr, 1)))
        self._spec: list[_AxisSpec] = []
        self._y_before = memoryview(bytes(8)).cast("q")  # Y runs among the first k (k = 0..n)
        self._at = 0
        self._last: tuple[int, ...] = ()
        self._pending: int | None = None  # runs of the speculation advanced to, not yet set

    @property
    def decoders(self) -> tuple[QuadratureDecoder, QuadratureDecoder]:
        """The X and Y decoders (up to date with every edge the MCU has served)."""
        if self._pending is not None:
            self._materialise()
        return self._decs

    def _materialise(self) -> None:
        runs = self._pending
        assert runs is not None
        self._pending = None
        dx, dy = self._decs
        (
            dx.state,
            dx.count,
            dx.illegal,
            dx.still,
            dy.state,
            dy.count,
            dy.illegal,
            dy.still,
        ) = fields = self._prefix(runs)
        self._last = fields

    def install(self) -> None:
        """Unmask lines 0..3 on both edges and register the handlers (with the batch form)."""
        mcu = self._mcu
        mcu.exti.configure(0b1111, rising=True, falling=True)
        for line in range(4):
            mcu.nvic.set_handler(Irq.EXTI0 + line, self.handler(line), PRIO_EXTI, batch=self)

    def uninstall(self) -> None:
        """Mask the encoder lines and disable their vectors (a restart in timer mode)."""
        mcu = self._mcu
        mcu.exti.imr = mcu.exti.imr & ~0b1111
        for line in range(4):
            mcu.nvic.disable(Irq.EXTI0 + line)

    def handler(self, line: int) -> Callable[[], int]:
        """The EXTI handler of ``line`` (0..3)."""
        mcu = self._mcu
        exti = mcu.exti
        gpio = mcu.gpio
        bit = 1 << line
        axis = line >> 1
        dec = self.decoders[axis]
        shift = 2 * axis

        def on_edge() -> int:
            exti.pr = bit
            v = gpio.idr >> shift
            if self._pending is not None:
                self._materialise()
            return 6 + dec.edge((v & 1) << 1 | (v >> 1) & 1)

        return on_edge

    def counts(self) -> tuple[int, int]:
        """Both hardware-sense counters (read together with interrupts masked)."""
        dx, dy = self.decoders
        return dx.count, dy.count

    # ---- batch form (ExtiBatchHandler) ----------------------------------------------------

    def save(self) -> Any:
        return tuple((d.state, d.count, d.illegal, d.still) for d in self.decoders)

    def restore(self, state: Any) -> None:
        for d, (st, count, illegal, still) in zip(self.decoders, state, strict=True):
            d.state, d.count, d.illegal, d.still = st, count, illegal, still

    # ---- prefix form (ExtiBatchPrefix): one evaluation per plan, applied pass by pass ----

    def _fields(self) -> tuple[int, ...]:
        dx, dy = self.decoders
        return (dx.state, dx.count, dx.illegal, dx.still, dy.state, dy.count, dy.illegal, dy.still)

    def speculate(
        self, irqs: NDArray[np.int64], idr: NDArray[np.int64], starts: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        """Each run's cost, as :meth:`run_batch` gives, without applying the runs; per axis
        the AB states read and the running sums are kept for :meth:`advance`."""
        n = irqs.size
        costs = np.full(n, _LEGAL, np.int64)
        is_y = irqs >= Irq.EXTI2
        y_before = np.zeros(n + 1, np.int64)
        np.cumsum(is_y, out=y_before[1:])
        spec: list[_AxisSpec] = []
        for a, dec in enumerate(self.decoders):
            idx = np.flatnonzero(is_y if a else ~is_y)  # this axis's runs, in order
            key = np.empty(idx.size + 1, np.int64)
            key[0] = dec.state
            key[1:] = _AB_OF[(idr[idx] >> (2 * a)) & 3]
            tr = (key[:-1] << 2) | key[1:]
            move = np.empty(idx.size + 1, np.int64)
            move[0] = 0
            np.cumsum(_MOVE[tr], out=move[1:])
            odd = None
            bad = _IS_ILLEGAL[tr]
            still = _IS_STILL[tr]
            if bad.any() or still.any():
                n_bad = np.zeros(idx.size + 1, np.int64)
                np.cumsum(bad, out=n_bad[1:])
                n_still = np.zeros(idx.size + 1, np.int64)
                np.cumsum(still, out=n_still[1:])
                odd = (n_bad.data, n_still.data)
                costs[idx[bad]] = _ILLEGAL
            spec.append(
                (
                    key.data,
                    move.data,
                    odd,
                    dec.count,
                    dec.illegal,
                    dec.still,
                )
            )
        self._spec = spec
        self._y_before = y_before.data
        self._at = 0
        self._last = self._fields()
        return costs

    def _prefix(self, runs: int) -> tuple[int, ...]:
        """Both decoders' fields after the first ``runs`` speculated runs."""
        out: list[int] = []
        y_before = self._y_before
        last = len(y_before) - 1
        k = runs if runs < last else last
        y = y_before[k]
        for a, (key, move, odd, c0, i0, s0) in enumerate(self._spec):
            j = y if a else k - y  # runs of this axis among the first ``runs``
            ill, still = i0, s0
            if odd is not None:
                ill, still = i0 + odd[0][j], s0 + odd[1][j]
            out += (key[j], wrap_i32(c0 + move[j]), ill, still)
        return tuple(out)

    def advance(self, runs: int) -> None:
        """Set both decoders to their state after the first ``runs`` speculated runs (done
        when they are next read: every access goes through :attr:`decoders`, the handlers
        and :meth:`counts` included)."""
        self._pending = runs
        self._at = runs

    def intact(self, runs: int) -> bool:
        """Whether the decoders are as after the first ``runs`` speculated runs."""
        if self._pending is not None and runs == self._pending:
            return True  # nothing has read, let alone changed, them since the advance
        now = self._fields()
        if runs == self._at:
            return now == self._last
        if now != self._prefix(runs):
            return False
        self._at = runs
        self._last = now
        return True

    def run_batch(
        self, irqs: NDArray[np.int64], idr: NDArray[np.int64], starts: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        """Apply the handler runs in order; each one's cost (what the scalar handler returns)."""
        if irqs.size <= _SMALL_BATCH:
            return self._run_loop(irqs.tolist(), idr.tolist())
        return self._run_numpy(irqs, idr)

    def _run_numpy(self, irqs: NDArray[np.int64], idr: NDArray[np.int64]) -> NDArray[np.int64]:
        costs = np.full(irqs.size, _LEGAL, np.int64)
        is_y = irqs >= Irq.EXTI2
        for a, dec in enumerate(self.decoders):
            idx = np.flatnonzero(is_y) if a else np.flatnonzero(~is_y)
            if not idx.size:
                continue
            key = np.empty(idx.size + 1, np.int64)
            key[0] = dec.state
            key[1:] = _AB_OF[(idr[idx] >> (2 * a)) & 3]
            tr = (key[:-1] << 2) | key[1:]
            bad = _IS_ILLEGAL[tr]
            n_bad = int(np.count_nonzero(bad))
            dec.count = wrap_i32(dec.count + int(_MOVE[tr].sum()))
            dec.illegal += n_bad
            dec.still += int(np.count_nonzero(_IS_STILL[tr]))
            dec.state = int(key[-1])
            if n_bad:
                costs[idx[bad]] = _ILLEGAL
        return costs

    def _run_loop(self, irqs: list[int], idr: list[int]) -> NDArray[np.int64]:
        dx, dy = self.decoders
        sx, sy = dx.state, dy.state
        mx = my = bx = by = zx = zy = 0
        table = QUAD_TABLE
        ab_of = _AB_LIST
        y_from = int(Irq.EXTI2)
        out = [_LEGAL] * len(irqs)
        for k, irq in enumerate(irqs):
            v = idr[k]
            if irq < y_from:
                ab = ab_of[v & 3]
                step = table[sx << 2 | ab]
                sx = ab
                if step == ILLEGAL:
                    bx += 1
                    out[k] = _ILLEGAL
                elif step:
                    mx += step
                else:
                    zx += 1
            else:
                ab = ab_of[(v >> 2) & 3]
                step = table[sy << 2 | ab]
                sy = ab
                if step == ILLEGAL:
                    by += 1
                    out[k] = _ILLEGAL
                elif step:
                    my += step
                else:
                    zy += 1
        dx.state, dy.state = sx, sy
        dx.count = wrap_i32(dx.count + mx)
        dy.count = wrap_i32(dy.count + my)
        dx.illegal += bx
        dy.illegal += by
        dx.still += zx
        dy.still += zy
        return np.array(out, np.int64)


class TimerEncoders:
    """Both encoders counted by TIM2 (X) and TIM3 (Y) in encoder mode (x4, filtered).

    Args:
        mcu: the MCU (its board wiring routes pins 0/1 to TIM2 and 2/3 to TIM3).
        icf: input filter ICxF of both channels.
    """

    def __init__(self, mcu: Mcu, icf: int) -> None:
        self._mcu = mcu
        self._tims = (mcu.tim2, mcu.tim3)
        for tim in self._tims:
            tim.configure_encoder(sms=3, ic1f=icf, ic2f=icf, arr=0xFFFF)
            tim.enable()
        self.unwrappers = (TimerUnwrapper(mcu.tim2.cnt), TimerUnwrapper(mcu.tim3.cnt))

    def uninstall(self) -> None:
        """Stop both timers (a restart in EXTI mode)."""
        for tim in self._tims:
            tim.disable()

    def latch(self) -> tuple[int, int, int]:
        """Read TIM2_CNT and TIM3_CNT back to back and unwrap: (cycles, count_x, count_y)."""
        ux, uy = self.unwrappers
        cnt_x = self._tims[0].cnt
        cnt_y = self._tims[1].cnt
        cycles = ux.read(cnt_x) + uy.read(cnt_y)
        return cycles, ux.count, uy.count


class GyroInput:
    """USART1 receive of the gyro frames into a :class:`GyroReceiver`.

    Args:
        mcu: the MCU.
        receiver: the parser the bytes go to.
        mode: ``dma`` (circular DMA + idle line + half/complete transfer) or ``rxne``.
        baud: the gyro's baud rate.

    Attributes:
        overruns: RXNE mode: bytes the USART lost (ORE seen by the handler).
    """

    def __init__(self, mcu: Mcu, receiver: GyroReceiver, mode: str, baud: int) -> None:
        self._mcu = mcu
        self.receiver = receiver
        self.mode = mode
        self.overruns = 0
        u = mcu.usart1
        u.cr1 = 0
        u.set_baud(baud)
        self._mem = bytearray(GYRO_DMA_BYTES)
        self._rd = 0
        if mode == "dma":
            u.cr3 = CR3_DMAR
            u.rx_dma.start_rx(self._mem, circular=True)
            u.rx_dma.configure_interrupts(half=True, complete=True)
            u.cr1 = CR1_UE | CR1_RE | CR1_IDLEIE
            mcu.nvic.set_handler(Irq.USART1, self.on_idle, PRIO_GYRO)
            mcu.nvic.set_handler(Irq.DMA2_STREAM2, self.on_dma, PRIO_GYRO)
        else:
            u.rx_dma.disable()
            u.cr3 = 0
            u.cr1 = CR1_UE | CR1_RE | CR1_RXNEIE
            mcu.nvic.set_handler(Irq.USART1, self.on_byte, PRIO_GYRO)
            mcu.nvic.disable(Irq.DMA2_STREAM2)

    def on_byte(self) -> int:
        """USART1 RXNE: one byte into the parser."""
        u = self._mcu.usart1
        if u.sr & SR_ORE:
            self.overruns += 1
        return int(GYRO.rxne) + self.receiver.feed_byte(u.dr)

    def on_idle(self) -> int:
        """USART1 idle line: drain the DMA ring up to the write position."""
        u = self._mcu.usart1
        _ = u.sr
        _ = u.dr
        return _GYRO_IDLE + self._drain()

    def on_dma(self) -> int:
        """DMA2 Stream 2 half/complete transfer: drain the ring."""
        self._mcu.usart1.rx_dma.clear_flags(FLAG_HTIF | FLAG_TCIF)
        return _GYRO_DMA + self._drain()

    def _drain(self) -> int:
        dma = self._mcu.usart1.rx_dma
        size = len(self._mem)
        pos = (size - dma.ndtr) % size
        rd = self._rd
        if pos == rd:
            return self.receiver.feed_chunk(b"")
        mem = self._mem
        chunk = mem[rd:pos] if pos > rd else mem[rd:] + mem[:pos]
        self._rd = pos
        return self.receiver.feed_chunk(chunk)
