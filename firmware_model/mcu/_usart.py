"""USART (8N1, oversampling by 16) with RXNE / idle-line interrupts and DMA in both directions.

Registers modelled (RM0090 section 30):

- ``BRR``: the bit time is ``BRR`` peripheral-clock cycles (oversampling by 16, USARTDIV =
  BRR / 16), i.e. ``BRR * apb_div`` CPU cycles; a character (start + 8 data + stop) is 10 bits.
  :meth:`Usart.set_baud` writes ``BRR = round(f_PCLK / baud)`` (half up).
- ``CR1``: ``UE`` (13), ``TE`` (3), ``RE`` (2), ``IDLEIE`` (4), ``RXNEIE`` (5, also enables the
  overrun interrupt), ``TCIE`` (6), ``TXEIE`` (7).  ``CR3``: ``DMAR`` (6), ``DMAT`` (7).
- ``SR``: ``FE`` (1), ``NF`` (2), ``ORE`` (3), ``IDLE`` (4), ``RXNE`` (5), ``TC`` (6), ``TXE`` (7).
  ``RXNE`` and ``TC`` are rc_w0; ``ORE``, ``NF``, ``FE`` and ``IDLE`` clear by a read of ``SR``
  followed by a read of ``DR``; reading ``DR`` clears ``RXNE``; writing ``DR`` clears ``TC``
  after an ``SR`` read.
- ``DR``: received byte / byte to send.

Receive: the world schedules each byte at the cycle its stop bit completes. Without DMA the
byte goes to ``DR`` and sets ``RXNE``; a byte that completes while ``RXNE`` is still set is
lost and sets ``ORE`` (:attr:`Usart.overruns`). With ``DMAR`` and the stream enabled, the byte
goes to memory at that cycle. ``IDLE`` is set one character time after the stop bit of a byte
when no start bit has begun by then (a byte's start bit is one character time before its
completion); the world must therefore schedule a byte before the run passes its start bit.

Transmit: a byte written to ``DR`` (by the CPU or DMA) moves to the shift register when it is
free and completes one character time later; DMA refills ``DR`` the cycle it empties, so a DMA
transfer leaves back to back. :meth:`Usart.drain_tx` returns the bytes with their completion
cycles.
"""

from __future__ import annotations

from bisect import bisect_left
from collections.abc import Callable
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from firmware_model.mcu._core import NEVER, Core
from firmware_model.mcu._dma import FLAG_HTIF, FLAG_TCIF, DmaStream
from firmware_model.mcu._errors import McuError, ScheduleError

SR_FE: Final = 1 << 1
SR_NF: Final = 1 << 2
SR_ORE: Final = 1 << 3
SR_IDLE: Final = 1 << 4
SR_RXNE: Final = 1 << 5
SR_TC: Final = 1 << 6
SR_TXE: Final = 1 << 7

CR1_RE: Final = 1 << 2
CR1_TE: Final = 1 << 3
CR1_IDLEIE: Final = 1 << 4
CR1_RXNEIE: Final = 1 << 5
CR1_TCIE: Final = 1 << 6
CR1_TXEIE: Final = 1 << 7
CR1_UE: Final = 1 << 13

CR3_DMAR: Final = 1 << 6
CR3_DMAT: Final = 1 << 7

#: Error flags the world can attach to a received byte.
RX_FRAMING_ERROR: Final = 1
RX_NOISE: Final = 2

BITS_PER_CHAR: Final = 10  # start + 8 data + stop

#: Bytes per schedule_rx call up to which its checks run in a plain loop rather than numpy.
_SMALL: Final = 64


class Usart:
    """One USART with its receive and transmit DMA streams."""

    def __init__(
        self, core: Core, name: str, exc: int, apb_div: int, rx_dma: DmaStream, tx_dma: DmaStream
    ) -> None:
        self._core = core
        self.name = name
        self._exc = exc
        self._apb_div = apb_div
        self.rx_dma = rx_dma
        self.tx_dma = tx_dma
        rx_dma.sync = self._sync
        rx_dma.on_change = self._rx_arm
        core.add_lazy(self._sync)  # DMA memory is current when a handler starts
        self._brr = 16
        self.char_cycles = BITS_PER_CHAR * 16 * apb_div
        self._cr1 = 0
        self._cr3 = 0
        # Receive.
        self._dr_rx = 0
        self._rx_flags = 0  # RXNE, ORE, FE, NF, IDLE
        self._sr_seen = 0  # flags seen by the last SR read (clear sequence)
        # Bytes scheduled and not yet received: completion cycles, values, error flags.
        self._rx_cyc_l: list[int] = []
        self._rx_val = b""
        self._rx_err: NDArray[np.uint8] = np.zeros(0, np.uint8)
        self._rx_any_err = False  # some buffered byte carries an error flag
        self._rx_ptr = 0
        self._rx_due = NEVER  # completion cycle of byte _rx_ptr (NEVER: none waits)
        self._rx_last = -1
        self._rx_gen = 0
        self._rx_ev: int | None = None  # the pending receive event (sequence number)
        self._idle_last: tuple[int, int] | None = None  # last byte scheduled, its idle check
        self._idle_decided = -(1 << 62)  # no idle-line decision yet
        #: Bytes lost because RXNE was still set when they completed.
        self.overruns = 0
        #: Bytes received with a framing error / with noise.
        self.framing_errors = 0
        self.noise_errors = 0
        #: Bytes received (into DR or memory) and bytes ignored (receiver disabled).
        self.rx_bytes = 0
        self.rx_ignored = 0
        # Transmit.
        self._dr_free = 0  # cycle at which DR empties (TXE rises)
        self._shift_free = 0  # cycle at which the last byte completes
        self._tc_clear_at = -1  # TC was cleared at this cycle (set again by a later completion)
        self._tx_runs: list[tuple[int, int, int]] = []  # (first completion, char, bytes)
        self._tx_data: list[bytes] = []
        self._tx_gen = 0
        #: Bytes the CPU wrote to DR while TXE was clear (the previous byte was overwritten).
        self.tx_overwrites = 0
        self.tx_bytes = 0

    # ----------------------------------------------------------- configuration
    @property
    def brr(self) -> int:
        """USART_BRR: bit time in peripheral-clock cycles (oversampling by 16)."""
        return self._brr

    @brr.setter
    def brr(self, value: int) -> None:
        if isinstance(value, bool) or not isinstance(value, int) or not 16 <= value <= 0xFFFF:
            raise ValueError(f"{self.name} BRR: expected 16..65535, got {value!r}")
        self._brr = value
        self.char_cycles = BITS_PER_CHAR * value * self._apb_div

    def set_baud(self, baud: int) -> int:
        """Write BRR for ``baud`` (rounded half up); returns the actual baud rate (floor)."""
        pclk = self._core.hclk_hz // self._apb_div
        if not 0 < baud <= pclk // 16:
            raise ValueError(f"{self.name}: baud {baud} out of range for a {pclk} Hz clock")
        self.brr = (2 * pclk + baud) // (2 * baud)
        return pclk // self._brr

    @property
    def bit_cycles(self) -> int:
        """CPU cycles per bit."""
        return self._brr * self._apb_div

    @property
    def cr1(self) -> int:
        """USART_CR1 (UE, TE, RE, IDLEIE, RXNEIE, TCIE, TXEIE)."""
        return self._cr1

    @cr1.setter
    def cr1(self, value: int) -> None:
        self._sync(self._core.now)
        self._cr1 = value
        self._rx_arm()
        self._tx_arm()
        self._update_level()

    @property
    def cr3(self) -> int:
        """USART_CR3 (DMAR, DMAT)."""
        return self._cr3

    @cr3.setter
    def cr3(self, value: int) -> None:
        self._sync(self._core.now)
        self._cr3 = value
        self._rx_arm()

    # --------------------------------------------------------------- registers
    @property
    def sr(self) -> int:
        """USART_SR at the current cycle."""
        now = self._core.now
        self._sync(now)
        value = self._rx_flags | self._tx_flags(now)
        self._sr_seen = value
        return value

    @sr.setter
    def sr(self, value: int) -> None:
        # rc_w0 bits: RXNE and TC.
        now = self._core.now
        self._sync(now)
        if not value & SR_RXNE:
            self._rx_flags &= ~SR_RXNE
        if not value & SR_TC and self._tx_flags(now) & SR_TC:
            self._tc_clear_at = now
        self._update_level()

    @property
    def dr(self) -> int:
        """Read USART_DR: the received byte; clears RXNE (and flags seen by the last SR read)."""
        self._sync(self._core.now)
        self._rx_flags &= ~(SR_RXNE | (self._sr_seen & (SR_ORE | SR_NF | SR_FE | SR_IDLE)))
        self._sr_seen = 0
        self._update_level()
        return self._dr_rx

    @dr.setter
    def dr(self, value: int) -> None:
        if not 0 <= value <= 0xFF:
            raise ValueError(f"{self.name} DR: expected a byte, got {value!r}")
        now = self._core.now
        if self._sr_seen & SR_TC:
            self._tc_clear_at = now
        self._sr_seen = 0
        if now < self._dr_free:
            # DR still full: the byte waiting there is replaced.
            if len(self._tx_data[-1]) != 1:
                raise McuError(f"{self.name}: DR written while a DMA transfer feeds it")
            self.tx_overwrites += 1
            self._tx_data[-1] = bytes([value])
            return
        self._send(now, bytes([value]))

    # ----------------------------------------------------------------- receive
    def schedule_rx(
        self, cycles: ArrayLike, values: ArrayLike, errors: ArrayLike | None = None
    ) -> None:
        """Schedule received bytes: ``values[i]`` completes its stop bit at ``cycles[i]``.

        Args:
            cycles: int64, strictly increasing, after every byte scheduled so far.
            values: uint8 byte values.
            errors: optional uint8 flags per byte: 1 framing error, 2 noise.

        Raises:
            ScheduleError: bad shapes or values, cycles out of order or in the past, or a byte
                whose start bit lies before an idle-line decision already taken.
        """
        cyc = np.asarray(cycles, dtype=np.int64)
        val = np.asarray(values)
        err = None if errors is None else np.asarray(errors)
        if cyc.ndim != 1 or val.shape != cyc.shape or (err is not None and err.shape != cyc.shape):
            raise ScheduleError("cycles, values and errors must be 1-D arrays of one length")
        n = cyc.size
        if n == 0:
            return
        if (val.dtype != np.uint8 and np.any((val < 0) | (val > 255))) or (
            err is not None and np.any((err < 0) | (err > 3))
        ):
            raise ScheduleError("values must be bytes and errors 0..3")
        cyc_l: list[int] = cyc.tolist()
        n = len(cyc_l)  # (an int: ``cyc.size`` is untyped)
        first = cyc_l[0]
        if first < self._core.now or first <= self._rx_last:
            raise ScheduleError(
                f"{self.name}: byte at cycle {first} is in the past or out of order "
                f"(now {self._core.now}, last scheduled {self._rx_last})"
            )
        # Idle-line checks come one character after every byte followed by a gap of two
        # characters or more, and after the last.
        c2 = 2 * self.char_cycles
        ends = self._before_gaps(cyc, cyc_l, c2)
        if ends is None:
            raise ScheduleError(f"{self.name}: byte cycles must be strictly increasing")
        ends.append(n - 1)
        if first - self.char_cycles < self._idle_decided:
            raise ScheduleError(
                f"{self.name}: the start bit of the byte at cycle {first} precedes the idle-line "
                f"decision taken at cycle {self._idle_decided}; schedule bytes at least one "
                "character time ahead"
            )
        keep = self._rx_ptr
        if err is not None and not self._rx_any_err and err.any():
            # The first error flags: from now on the flags are kept (zeros before them).
            self._rx_any_err = True
            self._rx_err = np.zeros(len(self._rx_cyc_l), np.uint8)
        self._rx_val = self._rx_val[keep:] + val.astype(np.uint8, copy=False).tobytes()
        if self._rx_any_err:
            flags = np.zeros(cyc.size, np.uint8) if err is None else err.astype(np.uint8)
            self._rx_err = np.concatenate((self._rx_err[keep:], flags))
        self._rx_cyc_l = self._rx_cyc_l[keep:] + cyc_l if keep < len(self._rx_cyc_l) else cyc_l
        self._rx_ptr = 0
        self._rx_due = self._rx_cyc_l[0]
        self._rx_last = cyc_l[-1]
        # The check after the last byte of the previous call finds the line busy if these
        # bytes follow it without a gap: withdrawn, so that how the bytes were cut into calls
        # (the rig's windows) changes nothing, not even the count of events.
        if self._idle_last is not None and first - self._idle_last[0] < c2:
            self._core.cancel(self._idle_last[1])
        core = self._core
        char = self.char_cycles
        for i in ends:
            seq = core.schedule(cyc_l[i] + char, self._idle_check)
        self._idle_last = (cyc_l[-1], seq)
        self._rx_arm()

    @staticmethod
    def _before_gaps(cyc: NDArray[np.int64], cyc_l: list[int], gap: int) -> list[int] | None:
        """Indices of the bytes (completion cycles ``cyc``, also as ``cyc_l``) followed by at
        least ``gap`` cycles; None if the cycles are not strictly increasing. A few bytes (a
        gyro frame per 1 ms window) take a plain loop, which the compiled build runs as machine
        ints; many take numpy."""
        n = len(cyc_l)
        if n > _SMALL:
            gaps = np.diff(cyc)
            if int(gaps.min()) <= 0:
                return None
            if int(gaps.max()) < gap:
                return []  # (the common case: one frame's bytes back to back)
            out: list[int] = np.flatnonzero(gaps >= gap).tolist()
            return out
        ends: list[int] = []
        prev = cyc_l[0]
        for i in range(1, n):
            c = cyc_l[i]
            if c <= prev:
                return None
            if c - prev >= gap:
                ends.append(i - 1)
            prev = c
        return ends

    def _receiving(self) -> bool:
        return bool(self._cr1 & CR1_UE and self._cr1 & CR1_RE)

    def _dma_rx_active(self) -> bool:
        return bool(self._cr3 & CR3_DMAR and self.rx_dma.enabled)

    def _rx_arm(self) -> None:
        """Plan the next receive event (a byte without DMA, an HT/TC crossing with DMA); the
        one planned before, if still pending, is withdrawn (it would find nothing to do)."""
        self._rx_gen += 1
        if self._rx_ev is not None:
            self._core.cancel(self._rx_ev)
            self._rx_ev = None
        ptr = self._rx_ptr
        n = len(self._rx_cyc_l)
        if ptr >= n or not self._receiving():
            return
        k = ptr
        if self._dma_rx_active():
            dma = self.rx_dma
            if dma.circular and not (dma._htie or dma._tcie):
                return  # nothing observable happens at a crossing: reads sync lazily
            half = dma.size - dma.size // 2
            k += (half if dma.pos < half else dma.size) - dma.pos - 1
            if k >= n:
                return
        gen = self._rx_gen
        self._rx_ev = self._core.schedule(self._rx_cyc_l[k], lambda t: self._rx_event(t, gen))

    def _rx_event(self, t: int, gen: int) -> None:
        if gen != self._rx_gen:
            return
        self._rx_ev = None
        self._sync(t + 1)
        self._rx_arm()

    def _sync(self, until: int) -> None:
        """Apply every scheduled byte that completed before ``until``."""
        if until <= self._rx_due:
            return  # (the common case: a lazy sync before a handler with no byte due)
        ptr = self._rx_ptr
        cyc = self._rx_cyc_l
        n = len(cyc)
        if not self._receiving():
            end = ptr
            while end < n and cyc[end] < until:
                end += 1
            self.rx_ignored += end - ptr
            self._rx_ptr = end
        else:
            while ptr < n and cyc[ptr] < until:
                if self._dma_rx_active():
                    ptr = self._sync_dma(ptr, until)
                else:
                    self._receive_byte(ptr)
                    ptr += 1
                self._rx_ptr = ptr
        self._rx_due = cyc[self._rx_ptr] if self._rx_ptr < n else NEVER

    def _receive_byte(self, i: int) -> None:
        err = int(self._rx_err[i]) if self._rx_any_err else 0
        t = self._rx_cyc_l[i]
        if self._rx_flags & SR_RXNE:
            self.overruns += 1
            self._rx_flags |= SR_ORE
        else:
            self.rx_bytes += 1
            self._dr_rx = self._rx_val[i]
            self._rx_flags |= SR_RXNE
            if err & RX_FRAMING_ERROR:
                self._rx_flags |= SR_FE
                self.framing_errors += 1
            if err & RX_NOISE:
                self._rx_flags |= SR_NF
                self.noise_errors += 1
        self._update_level(t)

    def _sync_dma(self, ptr: int, until: int) -> int:
        """Move bytes ``ptr..`` (before ``until``) into DMA memory up to the next HT/TC."""
        dma = self.rx_dma
        size = dma.size
        half = size - size // 2
        stop_at = half if dma.pos < half else size
        room = stop_at - dma.pos
        end = min(ptr + room, bisect_left(self._rx_cyc_l, until, ptr))
        count = end - ptr
        vals = self._rx_val[ptr:end]
        dma.memory[dma.pos : dma.pos + count] = vals
        dma.pos += count
        self.rx_bytes += count
        errs = self._rx_err[ptr:end] if self._rx_any_err else None
        if errs is not None and errs.any():
            n_fe = int(np.count_nonzero(errs & RX_FRAMING_ERROR))
            n_nf = int(np.count_nonzero(errs & RX_NOISE))
            self.framing_errors += n_fe
            self.noise_errors += n_nf
            self._rx_flags |= (SR_FE if n_fe else 0) | (SR_NF if n_nf else 0)
        t_last = self._rx_cyc_l[end - 1]
        self._dr_rx = vals[-1]
        if dma.pos == half:
            dma._set_flag(FLAG_HTIF, t_last)
        if dma.pos == size:
            dma._set_flag(FLAG_TCIF, t_last)
            if dma.circular:
                dma.pos = 0
            else:
                dma.enabled = False
        return end

    def _idle_check(self, t: int) -> None:
        """One character after a byte: set IDLE unless the next byte's start bit has begun."""
        self._sync(t)
        self._idle_decided = t
        nxt = self._rx_ptr
        if nxt < len(self._rx_cyc_l) and self._rx_cyc_l[nxt] - self.char_cycles < t:
            return
        if not self._receiving():
            return
        self._rx_flags |= SR_IDLE
        self._update_level(t)

    # ---------------------------------------------------------------- transmit
    def _tx_flags(self, now: int) -> int:
        flags = 0
        if now >= self._dr_free:
            flags |= SR_TXE
            if now >= self._shift_free and self._shift_free > self._tc_clear_at:
                flags |= SR_TC
        return flags

    def _send(self, start: int, data: bytes) -> tuple[int, int]:
        """Queue ``data`` written from ``start`` on; returns the cycles of the first DR write
        and of the second byte's (every next one follows a character later)."""
        if not (self._cr1 & CR1_UE and self._cr1 & CR1_TE):
            raise McuError(f"{self.name}: transmit with UE or TE clear")
        n = len(data)
        c = self.char_cycles
        w0 = max(start, self._dr_free)
        h0 = max(w0, self._shift_free)
        self._dr_free = h0 + c * (n - 1)
        self._shift_free = h0 + c * n
        self._tx_runs.append((h0 + c, c, n))  # completions h0 + c * (1..n)
        self._tx_data.append(bytes(data))
        self.tx_bytes += n
        self._tx_arm()
        if self._cr1 & (CR1_TXEIE | CR1_TCIE):
            self._update_level()  # TXE and TC changed: the line sees them only through these
        return w0, h0

    def start_tx_dma(self, data: bytes | bytearray) -> None:
        """Enable the TX stream on ``data`` (requires CR3.DMAT): bytes leave back to back."""
        dma = self.tx_dma
        now = self._core.now
        if not self._cr3 & CR3_DMAT:
            raise McuError(f"{self.name}: TX DMA started with CR3.DMAT clear")
        if dma.enabled and dma.tx_last_write() >= now:
            raise McuError(f"{dma.name}: started while its previous transfer is running")
        if not data:
            raise ValueError(f"{dma.name}: NDTR must be at least 1")
        n = len(data)
        if n > 0xFFFF:
            raise ValueError(f"{dma.name}: NDTR is 16 bits; got {n} bytes")
        w0, h0 = self._send(now, bytes(data))
        c = self.char_cycles
        dma.tx_first, dma.tx_shift, dma.tx_char, dma.tx_count = w0, h0, c, n
        dma.size = n
        dma.enabled = True
        dma.gen += 1
        # write k (0-based) is at w0 for k = 0, else h0 + c * (k - 1)
        half = n - n // 2 - 1
        half_at = w0 if half == 0 else h0 + c * (half - 1)
        done_at = w0 if n == 1 else h0 + c * (n - 2)
        dma.tx_events(half_at, done_at)

    def _tx_arm(self) -> None:
        """Plan the TXE / TC interrupt request edges that the enables make visible."""
        self._tx_gen += 1
        if not self._cr1 & (CR1_TXEIE | CR1_TCIE):
            return
        gen = self._tx_gen
        now = self._core.now
        for when, bit in ((self._dr_free, CR1_TXEIE), (self._shift_free, CR1_TCIE)):
            if self._cr1 & bit and when > now:
                self._core.schedule(when, self._tx_event_for(gen))

    def _tx_event_for(self, gen: int) -> Callable[[int], None]:
        def event(t: int) -> None:
            if gen == self._tx_gen:
                self._update_level(t)

        return event

    def drain_tx(self) -> tuple[NDArray[np.int64], bytes]:
        """Bytes transmitted (completed) before the current cycle, with completion cycles."""
        now = self._core.now
        firsts: list[int] = []
        counts: list[int] = []
        chars: list[int] = []
        out_d: list[bytes] = []
        runs = self._tx_runs
        while runs:
            first, c, n = runs[0]
            if first >= now:
                break
            k = min(n, -(-(now - first) // c))  # completions before now
            firsts.append(first)
            chars.append(c)
            counts.append(k)
            data = self._tx_data[0]
            out_d.append(data[:k])
            if k == n:
                runs.pop(0)
                self._tx_data.pop(0)
            else:
                runs[0] = (first + c * k, c, n - k)
                self._tx_data[0] = data[k:]
                break
        if not firsts:
            return np.zeros(0, np.int64), b""
        if len(firsts) == 1:  # (the common case: one transfer's bytes)
            first, c, k = firsts[0], chars[0], counts[0]
            return np.arange(first, first + c * k, c, dtype=np.int64), out_d[0]
        # One arange for every run: completion j of run r is firsts[r] + chars[r] * j.
        idx = np.arange(sum(counts), dtype=np.int64)
        start = np.repeat(np.cumsum([0, *counts[:-1]]), counts)
        base = np.repeat(np.asarray(firsts, np.int64), counts)
        step = np.repeat(np.asarray(chars, np.int64), counts)
        return base + step * (idx - start), b"".join(out_d)

    # -------------------------------------------------------------- interrupts
    def _update_level(self, cycle: int | None = None) -> None:
        t = self._core.now if cycle is None else cycle
        cr1 = self._cr1
        flags = self._rx_flags | self._tx_flags(t)
        level = bool(
            (cr1 & CR1_RXNEIE and flags & (SR_RXNE | SR_ORE))
            or (cr1 & CR1_IDLEIE and flags & SR_IDLE)
            or (cr1 & CR1_TCIE and flags & SR_TC)
            or (cr1 & CR1_TXEIE and flags & SR_TXE)
        )
        self._core.set_level(self._exc, level, t)
