"""DMA streams bound to a USART (peripheral-to-memory receive, memory-to-peripheral transmit).

Registers modelled (RM0090 section 10), per stream: ``EN``, ``CIRC``, ``NDTR``, ``HTIE``,
``TCIE`` and the flags ``HTIF`` / ``TCIF`` of ``LISR``/``HISR`` (cleared through
``LIFCR``/``HIFCR``: :meth:`DmaStream.clear_flags`). Flag bit positions are those of stream 0
in ``LISR`` (``HTIF`` = bit 4, ``TCIF`` = bit 5); every stream uses them here.

Transfers take no time: a byte the USART receives is in memory at the cycle its stop bit
completes, and a transmit request is served at the cycle TXE rises (no bus contention and no
FIFO are modelled). The half-transfer flag rises when ``NDTR`` reaches ``N // 2``, the
transfer-complete flag when it reaches 0 (and, in circular mode, ``NDTR`` reloads to ``N``).
"""

from __future__ import annotations

from collections.abc import Callable

from firmware_model.mcu._core import Core
from firmware_model.mcu._errors import McuError

FLAG_HTIF = 0x10
FLAG_TCIF = 0x20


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
        self.enabled = False
        self.circular = False
        self.size = 0  # NDTR at start (N)
        # Receive side: the firmware's buffer and the count of transfers in the current pass.
        self.memory = bytearray()
        self.pos = 0
        # Transmit side: cycles at which the bytes of the transfer in progress reach the DR.
        self.tx_writes: list[int] = []
        self.gen = 0  # bumped when the stream is disabled or restarted
        self.sync: Callable[[int], None] | None = None  # the owner's lazy update
        self.on_change: Callable[[], None] | None = None  # the owner re-plans its events

    # --------------------------------------------------------------- registers
    def configure_interrupts(self, *, half: bool = False, complete: bool = False) -> None:
        """SxCR.HTIE and SxCR.TCIE."""
        if self.sync is not None:
            self.sync(self._core.now)
        self._htie = half
        self._tcie = complete
        self._update_level()
        if self.on_change is not None:
            self.on_change()

    @property
    def flags(self) -> int:
        """HTIF (0x10) and TCIF (0x20) of this stream."""
        return self._flags

    def clear_flags(self, mask: int) -> None:
        """LIFCR/HIFCR: clear the flags set in ``mask``."""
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
        self.enabled = True
        self.gen += 1
        if self.on_change is not None:
            self.on_change()

    def disable(self) -> None:
        """SxCR.EN = 0."""
        if self.sync is not None:
            self.sync(self._core.now)
        self.enabled = False
        self.gen += 1
        if self.on_change is not None:
            self.on_change()

    @property
    def ndtr(self) -> int:
        """SxNDTR at the current cycle: transfers left in this pass."""
        now = self._core.now
        if self.sync is not None:
            self.sync(now)
        if self.direction == "rx":
            return self.size - self.pos if self.enabled else 0
        return sum(1 for w in self.tx_writes if w >= now)
