"""The device's request parser: PROTOCOL.md section 3 framing, one byte at a time, integer-only.

It finds exactly the frames ``protocol.StreamDecoder`` finds in the same bytes (tested), but is
written as the C firmware's byte-driven state machine: a 74-byte frame buffer, the CRC register
updated per byte from a table, and on a false start (a length above 64, a CRC mismatch) the
hunt resumes at the byte after the false sync *over the bytes already held*, so a good frame
that began inside a false one is still found.

Unlike the host's decoder it hands on every CRC-valid frame, whatever its version, type or
length: the command handler answers unknown types (``nack UNKNOWN_TYPE``) and short payloads
(``nack BAD_LENGTH``), which the host's decoder would only count.

Each call returns its cycle cost (:data:`firmware_model.firmware._devcosts.HOST_RX`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Final, NamedTuple

from firmware_model.firmware._devcosts import HOST_RX
from firmware_model.firmware._wire import (
    CRC_INIT,
    CRC_XOROUT,
    HDLC_TABLE,
    SYNC0,
    SYNC1,
    crc32_hdlc,
)
from protocol.catalogue import MAX_PAYLOAD

MAX_FRAME: Final = 10 + MAX_PAYLOAD
_HUNT: Final = int(HOST_RX.hunt)
_COLLECT: Final = int(HOST_RX.collect)
_CRC_BYTE: Final = int(HOST_RX.crc_byte)
_COMPLETE: Final = int(HOST_RX.complete)
_REFUSED: Final = int(HOST_RX.refused)
#: CRC register after the two sync bytes.
_CRC_SYNC: Final = crc32_hdlc(bytes((SYNC0, SYNC1)))


class RawFrame(NamedTuple):
    """A CRC-valid frame as the parser found it.

    Attributes:
        version: byte 2.
        type_id: byte 4.
        seq: byte 5 (the sender's sequence byte, echoed as ``req_seq``).
        payload: bytes 6 .. 5+L.
    """

    version: int
    type_id: int
    seq: int
    payload: bytes


@dataclass
class ParserCounters:
    """Counters of one parser (the device's view of its receive link).

    Attributes:
        bytes_in: bytes fed.
        frames: CRC-valid frames found.
        crc_errors: candidates whose CRC failed.
        oversize: candidates with a length byte above 64.
        bytes_skipped: bytes that belonged to no CRC-valid frame.
    """

    bytes_in: int = 0
    frames: int = 0
    crc_errors: int = 0
    oversize: int = 0
    bytes_skipped: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class RequestParser:
    """Byte-fed framing state machine; found frames are appended to :attr:`frames`.

    Attributes:
        frames: frames found and not yet taken by the command handler.
        counters: :class:`ParserCounters`.
    """

    def __init__(self) -> None:
        self._buf = bytearray(MAX_FRAME)
        self._n = 0
        self._total = 0
        self._crc = CRC_INIT
        self.frames: list[RawFrame] = []
        self.counters = ParserCounters()

    @property
    def held(self) -> int:
        """Bytes of a candidate frame held, waiting for the rest."""
        return self._n

    def reset(self) -> None:
        """Drop a partial candidate (firmware restart); counters are kept."""
        self._n = 0

    def feed_byte(self, byte: int) -> int:
        """Take one received byte; return the cycles this took (all re-scans included)."""
        self.counters.bytes_in += 1
        return self._push(byte & 0xFF)

    def _push(self, byte: int) -> int:
        """Advance by one byte; a false start re-scans the held bytes."""
        n = self._n
        buf = self._buf
        if n == 0:
            if byte == SYNC0:
                buf[0] = byte
                self._n = 1
            else:
                self.counters.bytes_skipped += 1
            return _HUNT
        if n == 1:
            if byte == SYNC1:
                buf[1] = byte
                self._n = 2
                self._crc = _CRC_SYNC
                return _HUNT
            # The A5 was no sync: skip it, and look at this byte afresh (it may be A5).
            self.counters.bytes_skipped += 1
            self._n = 0
            return _HUNT + self._push(byte)
        buf[n] = byte
        if n == 3:
            if byte > MAX_PAYLOAD:
                self.counters.oversize += 1
                return self._false_start(4)
            self._total = 10 + byte
        total = self._total if n >= 3 else MAX_FRAME
        n += 1
        if n <= total - 4:
            crc = self._crc
            self._crc = HDLC_TABLE[(crc ^ byte) & 0xFF] ^ (crc >> 8)
            cost = _COLLECT
        else:
            cost = _CRC_BYTE
        if n < total:
            self._n = n
            return cost
        stored = buf[n - 4] | buf[n - 3] << 8 | buf[n - 2] << 16 | buf[n - 1] << 24
        if stored != self._crc ^ CRC_XOROUT:
            self.counters.crc_errors += 1
            return cost + self._false_start(n)
        self._n = 0
        self.counters.frames += 1
        length = buf[3]
        self.frames.append(RawFrame(buf[2], buf[4], buf[5], bytes(buf[6 : 6 + length])))
        return cost + _COMPLETE

    def _false_start(self, held: int) -> int:
        """The candidate of ``held`` bytes is false: skip its first byte, re-scan the rest."""
        self.counters.bytes_skipped += 1
        rest = bytes(self._buf[1:held])
        self._n = 0
        cost = _REFUSED
        for b in rest:
            cost += self._push(b)
        return cost
