"""Transmit paths of the host link: the USART2 ring with DMA, and CAN1's mailboxes and queue.

**Serial.** Frames are copied into a 1024-byte ring; a DMA transfer sends the contiguous bytes
from the ring's tail (up to its end). :meth:`SerialTx.kick` starts the next transfer when the
stream is idle (``SxCR.EN`` clear); while one runs, the transfer-complete interrupt is enabled
only if more bytes wait behind it, so a link that keeps up costs no interrupt at all. A stream
group (pose, velocity, raw of one step) is queued whole or not at all, and only into the part
of the ring outside the reply reserve: replies always find room.

**CAN.** Frames wait in a software FIFO; :meth:`CanTx.kick` loads its head into a free
mailbox only while the head's identifier is above every identifier already in a mailbox.
With bxCAN's transmit priority by identifier (``CAN_MCR.TXFP`` = 0) the mailboxes then always
leave in the order they were loaded, so the bus order is the queue order: no frame overtakes
an older one (equal identifiers would go by mailbox number, not by age, RM0090 "transmit
priority", and reorder the pieces of a tunnelled reply). In the usual case the queue is empty
at the tick and a pose's three frames go together into the three mailboxes, ``pose_c`` (the
highest identifier of the three) last, as PROTOCOL.md section 9 describes; velocity and raw
frames follow as mailboxes free up (CAN1_TX interrupt, enabled only while frames wait). A
stream group is queued whole or not at all (TX_OVERFLOW), and only outside the reply reserve.

Who calls :meth:`kick`: the tick handler at the end of its body (``cpu.at_end``), the
command handler, the flash handler and the transfer interrupts at once; in C every kick runs
with BASEPRI raised to the tick's priority, the model's handlers are atomic.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Final

from firmware_model.firmware._board import (
    CAN_QUEUE_FRAMES,
    CAN_REPLY_RESERVE,
    TX_REPLY_RESERVE,
    TX_RING_BYTES,
)
from firmware_model.firmware._devcosts import TX
from firmware_model.mcu import (
    FLAG_HTIF,
    FLAG_TCIF,
    IER_TMEIE,
    SR_TC,
    TSR_RQCP,
    TSR_TME,
    CanFrame,
    Mcu,
)

_RQCP_ALL: Final = TSR_RQCP[0] | TSR_RQCP[1] | TSR_RQCP[2]
_TME_ALL: Final = TSR_TME[0] | TSR_TME[1] | TSR_TME[2]


@dataclass
class TxCounters:
    """Transmit counters since boot.

    Attributes:
        frames: frames queued (stream and replies).
        bytes: bytes queued (serial) or data bytes queued (CAN).
        transfers: DMA transfers started (serial) or frames loaded into mailboxes (CAN).
        groups_dropped: stream groups refused for lack of room (TX_OVERFLOW).
        replies_dropped: replies refused for lack of room (should stay 0).
    """

    frames: int = 0
    bytes: int = 0
    transfers: int = 0
    groups_dropped: int = 0
    replies_dropped: int = 0


class SerialTx:
    """USART2 transmit ring served by DMA1 Stream 6."""

    def __init__(self, mcu: Mcu) -> None:
        self._usart = mcu.usart2
        self._dma = mcu.usart2.tx_dma
        self._ring = bytearray(TX_RING_BYTES)
        self._head = 0  # bytes ever queued
        self._tail = 0  # bytes ever handed to a finished transfer
        self._inflight = 0  # bytes of the transfer that may still run
        self._tcie = False
        self.counters = TxCounters()

    def _settle(self) -> None:
        if self._inflight and not self._dma.enabled:
            self._tail += self._inflight
            self._inflight = 0

    def free(self) -> int:
        """Bytes of the ring not holding unsent data."""
        self._settle()
        return TX_RING_BYTES - (self._head - self._tail)

    def idle(self) -> bool:
        """Nothing queued and the last byte has left the shift register (USART_SR.TC)."""
        self._settle()
        return self._head == self._tail and not self._dma.enabled and self._usart.sr & SR_TC != 0

    def put(self, data: bytes, *, reply: bool) -> bool:
        """Queue ``data`` (one frame or a whole group); False (nothing queued) if no room."""
        n = len(data)
        if n > self.free() - (0 if reply else TX_REPLY_RESERVE):
            return False
        at = self._head % TX_RING_BYTES
        first = min(n, TX_RING_BYTES - at)
        self._ring[at : at + first] = data[:first]
        if first < n:
            self._ring[: n - first] = data[first:]
        self._head += n
        self.counters.bytes += n
        return True

    def kick(self) -> None:
        """Start the next DMA transfer if the stream is idle; keep TCIE on while bytes wait."""
        dma = self._dma
        if not dma.enabled:
            self._tail += self._inflight  # the last transfer has finished (as _settle)
            self._inflight = 0
            pending = self._head - self._tail
            if pending:
                at = self._tail % TX_RING_BYTES
                n = min(pending, TX_RING_BYTES - at)
                dma.clear_flags(FLAG_HTIF | FLAG_TCIF)
                self._usart.start_tx_dma(bytes(self._ring[at : at + n]))
                self._inflight = n
                self.counters.transfers += 1
        want = self._head != self._tail + self._inflight
        if want != self._tcie:
            self._tcie = want
            dma.configure_interrupts(complete=want)

    def on_dma_irq(self) -> int:
        """DMA1_Stream6 transfer complete: clear the flags, start what waits; cycles."""
        self._dma.clear_flags(FLAG_HTIF | FLAG_TCIF)
        self.kick()
        return int(TX.dma_irq) + int(TX.kick)


class CanTx:
    """CAN1 transmit: a software FIFO in front of the three mailboxes.

    Args:
        mcu: the MCU.
        base_id: the device's ``can_base_id``.
    """

    def __init__(self, mcu: Mcu, base_id: int) -> None:
        self._can = mcu.can1
        self.base_id = base_id
        self._queue: deque[CanFrame] = deque()
        self._boxes: list[int | None] = [None, None, None]  # identifier loaded per mailbox
        self._tmeie = False
        self.counters = TxCounters()

    def room(self) -> int:
        """Free places in the software queue."""
        return CAN_QUEUE_FRAMES - len(self._queue)

    def idle(self) -> bool:
        """Nothing queued and every mailbox empty."""
        return not self._queue and self._can.tsr & _TME_ALL == _TME_ALL

    def put(self, frames: list[CanFrame], *, reply: bool) -> bool:
        """Queue frames (a stream group, or a reply cut into tunnel frames) whole; False
        (nothing queued) if there is no room."""
        if len(frames) > self.room() - (0 if reply else CAN_REPLY_RESERVE):
            return False
        self._queue.extend(frames)
        self.counters.frames += len(frames)
        self.counters.bytes += sum(len(f.data) for f in frames)
        return True

    def kick(self) -> None:
        """Load queued frames into free mailboxes in order; keep TMEIE on while frames wait."""
        can = self._can
        queue = self._queue
        boxes = self._boxes
        tsr = can.tsr
        for box, bit in enumerate(TSR_TME):
            if tsr & bit:
                boxes[box] = None
        while queue and None in boxes:
            top = max([-1, *(b for b in boxes if b is not None)])
            f = queue[0]
            if f.can_id <= top:
                break
            queue.popleft()
            loaded = can.transmit(f)
            assert loaded is not None
            boxes[loaded] = f.can_id
            self.counters.transfers += 1
        want = bool(queue)
        if want != self._tmeie:
            self._tmeie = want
            can.ier = (can.ier | IER_TMEIE) if want else (can.ier & ~IER_TMEIE)

    def on_tx_irq(self) -> int:
        """CAN1_TX: clear RQCPx, refill the mailboxes; cycles."""
        can = self._can
        moved = self.counters.transfers
        can.tsr = _RQCP_ALL
        self.kick()
        moved = self.counters.transfers - moved
        return int(TX.can_irq) + moved * int(TX.can_move)
