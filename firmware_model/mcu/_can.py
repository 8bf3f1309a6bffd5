"""bxCAN-style CAN controller and exact classic-CAN frame timing.

Frame timing (ISO 11898-1 classic frames): a frame's length in bits is its fields from SOF to
the end of EOF plus the stuff bits of *that* frame, found by building its bit stream with the
real CRC-15 (polynomial 0x4599, initial value 0) and counting one stuff bit after every five
equal bits from SOF to the end of the CRC sequence (a stuff bit counts towards the next run).
Unstuffed lengths are ``44 + 8n`` bits (11-bit identifier) and ``64 + 8n`` (29-bit), ``n`` the
data bytes (0 for a remote frame). Three recessive intermission bits follow before the next
frame may start. The worst case adds ``floor((g + 8n - 1) / 4)`` stuff bits with ``g = 34`` or
``54`` stuffable header bits (Davis, Burns, Bril and Lukkien, "Controller Area Network (CAN)
schedulability analysis: refuted, revisited and revised", Real-Time Systems 35, 2007): 132 bits
for an 8-byte standard frame and 157 for an extended one, 135 and 160 with the intermission.

Controller model (RM0090 section 32, bxCAN): three transmit mailboxes served by identifier
priority (``CAN_MCR.TXFP = 0``: lowest arbitration field first, then lowest mailbox number) or
in request order (``TXFP = 1``). A frame starts when the bus is idle (at the request, or after
the intermission that follows the previous frame) and completes at the end of its EOF, when
``RQCPx``/``TXOKx``/``TMEx`` are set and, with ``TMEIE``, ``CAN1_TX`` is requested. Receive
FIFO 0 holds three frames (``FMP0``, ``FULL0``, ``FOVR0``); a frame arriving when it is full
is an overrun: with ``RFLM = 0`` the newest frame replaces the last one, with ``RFLM = 1`` it
is discarded. ``FMPIE0``/``FFIE0``/``FOVIE0`` request ``CAN1_RX0``. Acceptance filtering is a
list of (identifier, mask, extended) banks; with no bank active nothing is received (as on
silicon). Not modelled: arbitration against other nodes (injected frames arrive at the cycle
given), error frames and counters, bus-off, FIFO 1, time-triggered mode; every frame is
acknowledged.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Final

from firmware_model.mcu._core import Core
from firmware_model.mcu._errors import McuError, ScheduleError

INTERMISSION_BITS: Final = 3

TSR_RQCP: Final = (1 << 0, 1 << 8, 1 << 16)
TSR_TXOK: Final = (1 << 1, 1 << 9, 1 << 17)
TSR_TME: Final = (1 << 26, 1 << 27, 1 << 28)
TSR_CODE_SHIFT: Final = 24

IER_TMEIE: Final = 1 << 0
IER_FMPIE0: Final = 1 << 1
IER_FFIE0: Final = 1 << 2
IER_FOVIE0: Final = 1 << 3

RF0R_FMP0: Final = 0x3
RF0R_FULL0: Final = 1 << 3
RF0R_FOVR0: Final = 1 << 4
RF0R_RFOM0: Final = 1 << 5


@dataclass(frozen=True)
class CanFrame:
    """A classic CAN frame.

    Attributes:
        can_id: 11-bit (standard) or 29-bit (extended) identifier.
        data: 0..8 data bytes (empty for a remote frame).
        extended: 29-bit identifier.
        rtr: remote transmission request (no data on the wire; ``dlc`` says how many asked).
        dlc: data length code 0..8; defaults to ``len(data)``.
    """

    can_id: int
    data: bytes = b""
    extended: bool = False
    rtr: bool = False
    dlc: int = field(default=-1)

    def __post_init__(self) -> None:
        limit = (1 << 29) if self.extended else (1 << 11)
        if not 0 <= self.can_id < limit:
            bits = 29 if self.extended else 11
            raise ValueError(f"CAN id: expected 0..{limit - 1} ({bits}-bit), got {self.can_id}")
        object.__setattr__(self, "data", bytes(self.data))
        if len(self.data) > 8:
            raise ValueError(f"CAN data: expected 0..8 bytes, got {len(self.data)}")
        if self.rtr and self.data:
            raise ValueError("a remote frame carries no data")
        dlc = len(self.data) if self.dlc < 0 else self.dlc
        if not 0 <= dlc <= 8 or (not self.rtr and dlc != len(self.data)):
            raise ValueError(f"CAN dlc: expected 0..8 matching the data, got {self.dlc}")
        object.__setattr__(self, "dlc", dlc)


# ------------------------------------------------------------------ bit stream
def _crc15_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 7
        for _ in range(8):
            crc = ((crc << 1) ^ 0x4599) if crc & 0x4000 else crc << 1
        table.append(crc & 0x7FFF)
    return table


_CRC15: Final = _crc15_table()


def crc15(value: int, nbits: int) -> int:
    """CAN CRC-15 (poly 0x4599, init 0) of the ``nbits``-bit big-endian bit string ``value``."""
    pad = -nbits % 8  # leading zeros do not change a CRC that starts from 0
    nbytes = (nbits + pad) // 8
    crc = 0
    for byte in value.to_bytes(nbytes, "big"):
        crc = ((crc << 8) & 0x7FFF) ^ _CRC15[((crc >> 7) ^ byte) & 0xFF]
    return crc


def _stuff_bits(last: int, run: int, value: int, nbits: int) -> tuple[int, int, int]:
    """Feed ``nbits`` bits of ``value`` (MSB first) to the stuffing state ``(last bit, run
    length)``; returns the new state and the stuff bits inserted. ``run == 0``: no bit yet."""
    stuffed = 0
    for i in range(nbits - 1, -1, -1):
        bit = (value >> i) & 1
        if bit == last and run > 0:
            run += 1
            if run == 5:  # five equal bits: the complement is inserted, starting a new run
                stuffed += 1
                last, run = 1 - bit, 1
        else:
            last, run = bit, 1
    return last, run, stuffed


def _stuff_table() -> list[tuple[int, int]]:
    """(state, byte) -> (new state, stuff bits); state = last bit * 5 + run length (0..4)."""
    out = []
    for state in range(10):
        for byte in range(256):
            last, run, stuffed = _stuff_bits(*divmod(state, 5), byte, 8)
            out.append((last * 5 + run, stuffed))
    return out


_STUFF: Final = _stuff_table()


def stuff_bit_count(value: int, nbits: int) -> int:
    """Stuff bits a transmitter inserts in the ``nbits``-bit stream ``value`` (MSB first)."""
    head = nbits % 8
    body = nbits - head
    last, run, stuffed = _stuff_bits(0, 0, value >> body, head)
    state = last * 5 + run
    for byte in (value & ((1 << body) - 1)).to_bytes(body // 8, "big"):
        state, n = _STUFF[state * 256 + byte]
        stuffed += n
    return stuffed


def _header_bits(frame: CanFrame) -> tuple[int, int]:
    """The frame's bits from SOF to the end of the data field: (value, length)."""
    rtr = 1 if frame.rtr else 0
    if frame.extended:
        base, ext = frame.can_id >> 18, frame.can_id & 0x3FFFF
        # SOF, ID[28:18], SRR=1, IDE=1, ID[17:0], RTR, r1, r0, DLC
        v = (((base << 2 | 0b11) << 18 | ext) << 3 | rtr << 2) << 4 | frame.dlc
        n = 1 + 11 + 2 + 18 + 3 + 4
    else:
        # SOF, ID[10:0], RTR, IDE=0, r0, DLC
        v = ((frame.can_id << 3) | rtr << 2) << 4 | frame.dlc
        n = 1 + 11 + 3 + 4
    for byte in frame.data:
        v = v << 8 | byte
        n += 8
    return v, n


def frame_bits(frame: CanFrame) -> int:
    """Bits on the bus from SOF to the end of EOF, stuff bits included (no intermission)."""
    v, n = _header_bits(frame)
    crc = crc15(v, n)
    stuffed = stuff_bit_count(v << 15 | crc, n + 15)
    return n + 15 + 1 + 2 + 7 + stuffed


def worst_case_frame_bits(n_bytes: int, extended: bool = False) -> int:
    """Worst-case :func:`frame_bits` for ``n_bytes`` data bytes (Davis et al. 2007)."""
    g = 54 if extended else 34
    return g + 8 * n_bytes + 10 + (g + 8 * n_bytes - 1) // 4


def arbitration_key(frame: CanFrame) -> int:
    """Lower wins arbitration: the identifier, RTR, SRR and IDE bits in bus order."""
    rtr = 1 if frame.rtr else 0
    if frame.extended:
        base, ext = frame.can_id >> 18, frame.can_id & 0x3FFFF
        return ((base << 2 | 0b11) << 19) | (ext << 1 | rtr)
    return (frame.can_id << 2 | rtr << 1) << 19


# ------------------------------------------------------------------ controller
class BxCan:
    """CAN1 of an STM32F4: three TX mailboxes, RX FIFO 0 of three frames."""

    def __init__(self, core: Core, name: str, tx_exc: int, rx0_exc: int, apb_div: int) -> None:
        self._core = core
        self.name = name
        self._tx_exc = tx_exc
        self._rx0_exc = rx0_exc
        self._apb_div = apb_div
        self.bit_cycles = 0
        self.txfp = False  # False: identifier priority, True: request order
        self.rflm = False  # receive FIFO locked mode
        self._ier = 0
        self._mail: list[CanFrame | None] = [None, None, None]
        self._mail_seq = [0, 0, 0]
        self._seq = 0
        self._tsr_flags = 0  # RQCPx | TXOKx
        self._tx_box = -1  # mailbox on the bus
        self._bus_free = 0  # cycle from which a new SOF may start
        self._arb_at = -1  # cycle of a planned arbitration
        self._log: deque[tuple[int, CanFrame]] = deque()
        self._fifo: deque[CanFrame] = deque()
        self._fovr = False
        self._filters: list[tuple[int, int, bool]] = []
        self._rx_last = -1
        self.tx_frames = 0
        self.tx_full = 0
        self.rx_frames = 0
        self.rx_overruns = 0
        self.rx_filtered = 0

    # ------------------------------------------------------------ configuration
    def set_bit_timing(self, prescaler: int, bs1: int, bs2: int) -> None:
        """CAN_BTR: BRP + 1 = ``prescaler`` (1..1024), TS1 + 1 = ``bs1`` (1..16), TS2 + 1 =
        ``bs2`` (1..8). One bit is ``prescaler * (1 + bs1 + bs2)`` APB1 cycles."""
        if not (1 <= prescaler <= 1024 and 1 <= bs1 <= 16 and 1 <= bs2 <= 8):
            raise ValueError(
                f"{self.name} BTR: prescaler 1..1024, bs1 1..16, bs2 1..8; "
                f"got {prescaler}, {bs1}, {bs2}"
            )
        self.bit_cycles = prescaler * (1 + bs1 + bs2) * self._apb_div

    def set_bitrate(self, bitrate: int) -> None:
        """Pick a bit timing giving exactly ``bitrate`` with a sample point near 87.5 %."""
        pclk = self._core.hclk_hz // self._apb_div
        for tq in range(25, 7, -1):
            bs2 = max(1, min(8, (tq + 4) // 8))
            bs1 = tq - 1 - bs2
            if pclk % (bitrate * tq) == 0 and pclk // (bitrate * tq) <= 1024 and bs1 <= 16:
                self.set_bit_timing(pclk // (bitrate * tq), bs1, bs2)
                return
        raise ValueError(f"{self.name}: no bit timing gives exactly {bitrate} bit/s")

    def set_filters(self, banks: list[tuple[int, int, bool]]) -> None:
        """Acceptance banks ``(id, mask, extended)``: accept if ``frame_id & mask == id & mask``."""
        self._filters = list(banks)

    def accept_all(self) -> None:
        """One bank per identifier kind with a zero mask: every frame is received."""
        self._filters = [(0, 0, False), (0, 0, True)]

    @property
    def ier(self) -> int:
        """CAN_IER: TMEIE, FMPIE0, FFIE0, FOVIE0."""
        return self._ier

    @ier.setter
    def ier(self, value: int) -> None:
        self._ier = value
        self._update_levels()

    # ----------------------------------------------------------------- transmit
    @property
    def tsr(self) -> int:
        """CAN_TSR: RQCPx, TXOKx, TMEx and CODE (next empty mailbox)."""
        value = self._tsr_flags
        for box in range(3):
            if self._mail[box] is None:
                value |= TSR_TME[box]
        return value | self._code() << TSR_CODE_SHIFT

    @tsr.setter
    def tsr(self, value: int) -> None:
        # rc_w1: writing RQCPx clears RQCPx and TXOKx.
        for box in range(3):
            if value & TSR_RQCP[box]:
                self._tsr_flags &= ~(TSR_RQCP[box] | TSR_TXOK[box])
        self._update_levels()

    def _code(self) -> int:
        for box in range(3):
            if self._mail[box] is None:
                return box
        return 0

    def transmit(self, frame: CanFrame) -> int | None:
        """Load ``frame`` into the first empty mailbox and request it (TXRQ).

        Returns the mailbox number, or None when all three are full (counted in
        :attr:`tx_full`).
        """
        if self.bit_cycles == 0:
            raise McuError(f"{self.name}: set the bit timing before transmitting")
        for box in range(3):
            if self._mail[box] is None:
                self._seq += 1
                self._mail[box] = frame
                self._mail_seq[box] = self._seq
                self._kick()
                return box
        self.tx_full += 1
        return None

    def abort(self, box: int) -> bool:
        """ABRQx: drop a request not yet on the bus; True if it was dropped."""
        if self._mail[box] is None or box == self._tx_box:
            return False
        self._mail[box] = None
        self._update_levels()
        return True

    def _kick(self) -> None:
        now = self._core.now
        if self._tx_box >= 0:
            return
        at = max(now, self._bus_free)
        if at == self._arb_at:
            return
        self._arb_at = at
        self._core.schedule(at, self._arbitrate)

    def _arbitrate(self, t: int) -> None:
        if t != self._arb_at or self._tx_box >= 0:
            return
        self._arb_at = -1
        best = -1
        best_key = None
        for box in range(3):
            frame = self._mail[box]
            if frame is None:
                continue
            key = (self._mail_seq[box],) if self.txfp else (arbitration_key(frame), box)
            if best_key is None or key < best_key:
                best, best_key = box, key
        if best < 0:
            return
        frame = self._mail[best]
        assert frame is not None
        self._tx_box = best
        self._core.schedule(t + frame_bits(frame) * self.bit_cycles, self._tx_done)

    def _tx_done(self, t: int) -> None:
        box = self._tx_box
        frame = self._mail[box]
        assert frame is not None
        self._tx_box = -1
        self._mail[box] = None
        self._tsr_flags |= TSR_RQCP[box] | TSR_TXOK[box]
        self._log.append((t, frame))
        self.tx_frames += 1
        self._bus_free = t + INTERMISSION_BITS * self.bit_cycles
        if any(m is not None for m in self._mail):
            self._kick()
        self._update_levels(t)

    def drain_tx(self) -> list[tuple[int, CanFrame]]:
        """Frames whose EOF completed before the current cycle: ``(end cycle, frame)``."""
        now = self._core.now
        out = []
        while self._log and self._log[0][0] < now:
            out.append(self._log.popleft())
        return out

    # ------------------------------------------------------------------ receive
    def inject(self, cycle: int, frame: CanFrame) -> None:
        """A frame from the bus whose EOF completes at ``cycle``."""
        if cycle < self._core.now or cycle < self._rx_last:
            raise ScheduleError(
                f"{self.name}: frame at cycle {cycle} is in the past or out of order"
            )
        self._rx_last = cycle
        self._core.schedule(cycle, lambda t: self._receive(t, frame))

    def _accepts(self, frame: CanFrame) -> bool:
        return any(
            ext == frame.extended and (frame.can_id & mask) == (fid & mask)
            for fid, mask, ext in self._filters
        )

    def _receive(self, t: int, frame: CanFrame) -> None:
        if not self._accepts(frame):
            self.rx_filtered += 1
            return
        if len(self._fifo) == 3:
            self.rx_overruns += 1
            self._fovr = True
            if not self.rflm:
                self._fifo[-1] = frame
        else:
            self._fifo.append(frame)
            self.rx_frames += 1
        self._update_levels(t)

    @property
    def rf0r(self) -> int:
        """CAN_RF0R: FMP0, FULL0, FOVR0."""
        n = len(self._fifo)
        return n | (RF0R_FULL0 if n == 3 else 0) | (RF0R_FOVR0 if self._fovr else 0)

    @rf0r.setter
    def rf0r(self, value: int) -> None:
        if value & RF0R_FOVR0:
            self._fovr = False
        if value & RF0R_RFOM0 and self._fifo:
            self._fifo.popleft()
        self._update_levels()

    def read_fifo0(self) -> CanFrame:
        """The frame at the head of FIFO 0 (CAN_RI0R, RDT0R, RDL0R, RDH0R); release it with
        ``rf0r = RF0R_RFOM0``."""
        if not self._fifo:
            raise McuError(f"{self.name}: FIFO 0 read while empty")
        return self._fifo[0]

    # --------------------------------------------------------------- interrupts
    def _update_levels(self, cycle: int | None = None) -> None:
        t = self._core.now if cycle is None else cycle
        ier = self._ier
        tx = bool(ier & IER_TMEIE and self._tsr_flags & (TSR_RQCP[0] | TSR_RQCP[1] | TSR_RQCP[2]))
        n = len(self._fifo)
        rx = bool(
            (ier & IER_FMPIE0 and n)
            or (ier & IER_FFIE0 and n == 3)
            or (ier & IER_FOVIE0 and self._fovr)
        )
        self._core.set_level(self._tx_exc, tx, t)
        self._core.set_level(self._rx0_exc, rx, t)
