"""DMA streams bound to a USART (peripheral-to-memory receive, memory-to-peripheral transmit).

Registers modelled (RM0090 section 10), per stream: ``EN``, ``CIRC``, ``NDTR``, ``HTIE``,
``TCIE`` and the flags ``HTIF`` / ``TCIF`` of ``LISR``/``HISR`` (cleared through
``LIFCR``/``HIFCR``: :meth:`DmaStream.clear_flags`). Flag bit positions are those of stream 0
in ``LISR`` (``HTIF`` = bit 4, ``TCIF`` = bit 5); every stream uses them here.

Transfers take no time: a byte the USART receives is in memory at the cycle its stop bit
completes, and a transmit request is served at the cycle TXE rises (no bus contention and no
FIFO are modelled). The half-transfer flag rises when ``NDTR`` reaches ``N // 2``, the
transfer-complete flag when it reaches 0 (and, in circular mode, ``NDTR`` reloads to ``N``).

A transmit transfer's two flag events are heap events only while their interrupt is enabled;
otherwise they are kept aside and applied when the stream is next looked at (``EN``, flags,
a clear, an enable, the statistics), in the order and with the count of events they would
have had: nothing observable differs, the kernel just does not stop for them.
"""

from __future__ import annotations

from bisect import insort
from collections.abc import Callable
from typing import Final

from firmware_model.mcu._core import Core
from firmware_model.mcu._errors import McuError

FLAG_HTIF: Final = 0x10
FLAG_TCIF: Final = 0x20


class DmaStream:
    """One DMA stream serving a USART direction."""

    def __init__(self, core: Core, name: str, exc: int, direction: str) -> None:
        self._core = core
        self.name = name
        self._exc = exc
        self.direction = direction  # "rx" (peripheral to memory) or "tx"
        self._flags = 0
        self._htie = False
        self._tcie = False
        self._enabled = False
        self.circular = False
        self.size = 0  # NDTR at start (N)
        # Receive side: the firmware's buffer and the count of transfers in the current pass.
        self.memory = bytearray()
        self.pos = 0
        # Transmit side: cycles at which the bytes of the transfer in progress reach the DR.
        # DR writes of the running transmit transfer: the first at ``tx_first``, the others
        # every ``tx_char`` cycles from ``tx_shift`` on (``tx_count`` in all).
        self.tx_first = -1
        self.tx_shift = 0
        self.tx_char = 0
        self.tx_count = 0
        self.gen = 0  # bumped when the stream is disabled or restarted
        self.sync: Callable[[int], None] | None = None  # the owner's lazy update
        self.on_change: Callable[[], None] | None = None  # the owner re-plans its events
        # Transmit flag events not in the heap: [cycle, seq, flag, gen] in time order.
        self._aside: list[list[int]] = []
        if direction == "tx":
            core.flushers.append(self._settle)
            core.halt_hooks.append(self._settle_at_halt)

    # --------------------------------------------------------------- registers
    @property
    def enabled(self) -> bool:
        """SxCR.EN."""
        if self._aside:
            self._apply(self._core.now)
        return self._enabled

    @enabled.setter
    def enabled(self, value: bool) -> None:
        if self._aside:
            self._apply(self._core.now)
        self._enabled = value

    def configure_interrupts(self, *, half: bool = False, complete: bool = False) -> None:
        """SxCR.HTIE and SxCR.TCIE."""
        if self.sync is not None:
            self.sync(self._core.now)
        if self._aside:
            self._apply(self._core.now)
        self._htie = half
        self._tcie = complete
        if self._aside and (half or complete):
            self._to_heap()
        self._update_level()
        if self.on_change is not None:
            self.on_change()

    @property
    def flags(self) -> int:
        """HTIF (0x10) and TCIF (0x20) of this stream."""
        if self._aside:
            self._apply(self._core.now)
        return self._flags

    def clear_flags(self, mask: int) -> None:
        """LIFCR/HIFCR: clear the flags set in ``mask``."""
        if self._aside:
            self._apply(self._core.now)
        self._flags &= ~mask
        self._update_level()

    def _set_flag(self, flag: int, cycle: int) -> None:
        self._flags |= flag
        self._update_level(cycle)

    def _update_level(self, cycle: int | None = None) -> None:
        level = bool(
            (self._flags & FLAG_HTIF and self._htie) or (self._flags & FLAG_TCIF and self._tcie)
        )
        self._core.set_level(self._exc, level, self._core.now if cycle is None else cycle)

    # --------------------------------------------------------------- transmit events
    def tx_events(self, half_at: int, done_at: int) -> None:
        """The flag events of the transfer just started (generation :attr:`gen`): HTIF at
        ``half_at``, TCIF (and EN cleared) at ``done_at``."""
        self._tx_event(half_at, FLAG_HTIF, self._htie)
        self._tx_event(done_at, FLAG_TCIF, self._tcie)

    def _tx_event(self, cycle: int, flag: int, enabled: bool) -> None:
        """One flag event of the running transfer: to the heap when its interrupt is enabled,
        else aside."""
        core = self._core
        seq = core.next_seq()
        if enabled:
            core.push(cycle, seq, self._event(flag, self.gen))
        else:
            insort(self._aside, [cycle, seq, flag, self.gen])

    def _event(self, flag: int, gen: int) -> Callable[[int], None]:
        def event(t: int) -> None:
            if gen == self.gen:
                if flag == FLAG_TCIF:
                    self._enabled = False
                self._set_flag(flag, t)

        return event

    def _apply(self, before: int, seq_limit: int | None = None) -> None:
        """Apply (and count as processed) the events kept aside of cycles before ``before``
        (and of cycle ``before`` with a sequence number below ``seq_limit``)."""
        aside = self._aside
        core = self._core
        while aside:
            cycle, seq, flag, gen = aside[0]
            if cycle > before or (cycle == before and (seq_limit is None or seq > seq_limit)):
                break
            aside.pop(0)
            core.events += 1
            if gen == self.gen:
                if flag == FLAG_TCIF:
                    self._enabled = False
                self._flags |= flag  # its interrupt is disabled: the level stays low

    def _to_heap(self) -> None:
        """An interrupt was enabled: its pending events go to the heap in their own order."""
        keep = []
        for ev in self._aside:
            cycle, seq, flag, gen = ev
            if self._htie if flag == FLAG_HTIF else self._tcie:
                self._core.push(cycle, seq, self._event(flag, gen))
            else:
                keep.append(ev)
        self._aside = keep

    def _settle(self) -> None:
        """Count the events that have happened (the statistics are read)."""
        if self._aside and self._core.halted is None:
            self._apply(self._core.now)

    def _settle_at_halt(self) -> None:
        """The MCU halts in the heap event being processed: events before it happened."""
        if self._aside:
            core = self._core
            self._apply(core.now, core.event_seq)

    # --------------------------------------------------------------- receive
    def start_rx(self, memory: bytearray, *, circular: bool = True) -> None:
        """Enable the stream into ``memory`` (NDTR = its length), circular or one-shot."""
        if self.direction != "rx":
            raise McuError(f"{self.name} is a transmit stream")
        if not isinstance(memory, bytearray) or not memory:
            raise ValueError(f"{self.name}: memory must be a non-empty bytearray")
        if len(memory) > 0xFFFF:
            raise ValueError(f"{self.name}: NDTR is 16 bits; got a {len(memory)}-byte buffer")
        self.memory = memory
        self.size = len(memory)
        self.circular = circular
        if self.sync is not None:
            self.sync(self._core.now)
        self.pos = 0
        self._enabled = True
        self.gen += 1
        if self.on_change is not None:
            self.on_change()

    def disable(self) -> None:
        """SxCR.EN = 0."""
        if self.sync is not None:
            self.sync(self._core.now)
        if self._aside:
            self._apply(self._core.now)
        self._enabled = False
        self.gen += 1
        if self.on_change is not None:
            self.on_change()

    @property
    def tx_writes(self) -> list[int]:
        """Cycles of the running transmit transfer's DR writes, in order."""
        if self.tx_count == 0:
            return []
        rest = range(
            self.tx_shift, self.tx_shift + self.tx_char * (self.tx_count - 1), self.tx_char
        )
        return [self.tx_first, *rest]

    def tx_last_write(self) -> int:
        """Cycle of the running transmit transfer's last DR write (-1 before any)."""
        if self.tx_count == 0:
            return -1
        if self.tx_count == 1:
            return self.tx_first
        return self.tx_shift + self.tx_char * (self.tx_count - 2)

    def tx_writes_from(self, now: int) -> int:
        """DR writes of the transmit transfer at or after ``now`` (NDTR while it runs)."""
        n = self.tx_count
        if n == 0 or self.tx_last_write() < now:
            return 0
        if self.tx_first >= now:
            return n
        # writes 1..n-1 are at tx_shift + tx_char * (k - 1); count those >= now
        if self.tx_shift >= now:
            return n - 1
        done = -(-(now - self.tx_shift) // self.tx_char)  # writes 1.. before now
        return max(0, n - 1 - done)

    @property
    def ndtr(self) -> int:
        """SxNDTR at the current cycle: transfers left in this pass."""
        now = self._core.now
        if self.sync is not None:
            self.sync(now)
        if self.direction == "rx":
            return self.size - self.pos if self._enabled else 0
        return self.tx_writes_from(now)
