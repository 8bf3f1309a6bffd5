"""Gyro input: KVH DSP-1760-style "Format A" frames, fed per byte (RXNE) or per chunk (DMA+IDLE).

Frame (36 bytes, big-endian; one real frame in tests/data/kvh-format-a-frame.json)::

    offset size field
    0      4    header FE 81 FF 55
    4      12   gyro x, y, z: float32 delta angles, rad
    16     12   accel x, y, z: float32, g
    28     1    status: bit0..2 gyro x/y/z valid, bit4..6 accel x/y/z valid, bits 3 and 7 zero
    29     1    sequence 0..127
    30     2    temperature, int16, degC
    32     4    CRC-32/MPEG-2 over bytes 0..31

Parsing: hunt for the header; collect 36 bytes, the CRC register updated per byte; at the
36th byte check the CRC. A CRC failure is a false start: the hunt restarts one byte after the
false header, over the bytes already received, so a good frame inside is never skipped. A
CRC-valid frame is then refused (counted, never integrated) when: status bit 3 or 7 or sequence
bit 7 is set (``FORMAT``); any of the six floats is NaN or Inf, or the yaw delta is 1/8 turn or
more (``VALUE``); the yaw gyro's valid bit is clear (``STATUS``, and ``status_fault`` is set
until a frame with the bit set arrives); its sequence equals the previous one (``STUCK``).
A sequence that advances by more than one is a gap: counted (``seq_gaps``, ``frames_missed``)
and latched, but the frame itself is good and accepted.

The yaw axis is the gyro's z axis (mounted up, CCW positive) unless configured otherwise.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Final

from firmware_model.firmware import _costs
from firmware_model.firmware._crc import (
    INIT,
    TABLE,
    crc32_mpeg2,
    crc32_mpeg2_fast,
    crc32_mpeg2_run,
)
from firmware_model.firmware._qformat import f32_to_ba64
from protocol.catalogue import StatusFlag

HEADER: Final = b"\xfe\x81\xff\x55"
FRAME_SIZE: Final = 36
CRC_SPAN: Final = 32
_CRC_AFTER_HEADER: Final = crc32_mpeg2(HEADER, INIT)
#: A whole frame's fields: header, the six float32 words, status, sequence, temperature, CRC.
_FIELDS: Final = struct.Struct(">4s6IBBhI")
_F_STATUS: Final = 7
_F_SEQ: Final = 8
_F_CRC: Final = 10
#: The exponent bits of a float32 word: all ones is NaN or Inf.
_EXP_ONES: Final = 0x7F800000
_FRAME_CHECK: Final = _costs.FRAME_CHECK.cycles

_FRAME_BAD: Final = int(StatusFlag.GYRO_FRAME_BAD)
#: Cycles of each refusing path of the 36th byte beyond FRAME_CHECK (measured, ``_costs``).
_REFUSE: Final = {name: cost.cycles for name, cost in _costs.FRAME_REFUSE.items()}
_RX_HUNT: Final = _costs.RX_HUNT.cycles
_RX_COLLECT: Final = _costs.RX_COLLECT.cycles
_CHUNK_BASE: Final = _costs.CHUNK_BASE.cycles
_CHUNK_SKIP: Final = _costs.CHUNK_SKIP.cycles
_CHUNK_CALL: Final = _costs.CHUNK_CALL.cycles
_CHUNK_FRAME: Final = _costs.CHUNK_FRAME.cycles
_CHUNK_CRC_MISS: Final = _costs.CHUNK_CRC_MISS.cycles
_FRAME_ACCEPT: Final = _costs.FRAME_ACCEPT.cycles
_SEQ_GAP: Final = int(StatusFlag.GYRO_SEQ_GAP)
_STATUS: Final = int(StatusFlag.GYRO_STATUS)

#: A sink takes an accepted yaw delta (signed BA64) and returns the cycles it took.
Sink = Callable[[int], int]


class FrameFault(enum.IntEnum):
    """Why a frame was refused."""

    CRC = 1  #: CRC mismatch: a false start, resynchronised
    FORMAT = 2  #: CRC-valid, but status bit 3/7 or sequence bit 7 set
    VALUE = 3  #: a float is NaN/Inf, or the yaw delta is 1/8 turn or more
    STATUS = 4  #: the yaw gyro's valid bit is clear
    STUCK = 5  #: same sequence number as the previous frame


_FAULT_COUNTER: Final = {
    FrameFault.CRC: "crc_errors",
    FrameFault.FORMAT: "format_errors",
    FrameFault.VALUE: "value_errors",
    FrameFault.STATUS: "status_errors",
    FrameFault.STUCK: "stuck",
}


@dataclass(frozen=True)
class GyroFrame:
    """The fields of one frame, as integers (float32 fields as their uint32 bit patterns).

    Attributes:
        gyro_words: x, y, z delta angles, float32 bit patterns (rad).
        accel_words: x, y, z accelerations, float32 bit patterns (g).
        status: status byte.
        sequence: sequence byte (0..127 in a valid frame).
        temperature_c: temperature, degC (int16).
    """

    gyro_words: tuple[int, int, int]
    accel_words: tuple[int, int, int]
    status: int
    sequence: int
    temperature_c: int

    def gyro_valid(self, axis: int) -> bool:
        """The status bit of gyro ``axis`` (0 x, 1 y, 2 z)."""
        return bool(self.status >> axis & 1)


def _word(buf: bytes | bytearray, at: int) -> int:
    return buf[at] << 24 | buf[at + 1] << 16 | buf[at + 2] << 8 | buf[at + 3]


def decode_frame(frame: bytes | bytearray) -> GyroFrame:
    """The fields of a 36-byte frame (no checks beyond the length).

    Raises:
        ValueError: ``frame`` is not 36 bytes.
    """
    if len(frame) != FRAME_SIZE:
        raise ValueError(f"gyro frame: expected {FRAME_SIZE} bytes, got {len(frame)}")
    temp = frame[30] << 8 | frame[31]
    return GyroFrame(
        (_word(frame, 4), _word(frame, 8), _word(frame, 12)),
        (_word(frame, 16), _word(frame, 20), _word(frame, 24)),
        frame[28],
        frame[29],
        temp - 0x10000 if temp & 0x8000 else temp,
    )


def encode_frame(frame: GyroFrame) -> bytes:
    """The 36 bytes of a frame, CRC included (for tests, vectors and simulated gyros).

    Raises:
        ValueError: a field does not fit its byte width.
    """
    words = (*frame.gyro_words, *frame.accel_words)
    if not all(0 <= w <= 0xFFFFFFFF for w in words):
        raise ValueError("gyro frame: float words must be uint32 bit patterns")
    if not (0 <= frame.status <= 255 and 0 <= frame.sequence <= 255):
        raise ValueError("gyro frame: status and sequence must be bytes")
    if not -32768 <= frame.temperature_c <= 32767:
        raise ValueError(f"gyro frame: temperature {frame.temperature_c} does not fit int16")
    body = bytearray(HEADER)
    for w in words:
        body += w.to_bytes(4, "big")
    body += bytes((frame.status, frame.sequence))
    body += (frame.temperature_c & 0xFFFF).to_bytes(2, "big")
    return bytes(body) + crc32_mpeg2(body).to_bytes(4, "big")


@dataclass
class GyroCounters:
    """Counters of a gyro receiver (all since construction).

    Attributes:
        frames_ok: frames accepted and handed to the sink.
        frames_bad: frames refused for any reason (sum of the five below).
        crc_errors, format_errors, value_errors, status_errors, stuck: per reason.
        seq_gaps: accepted frames whose sequence skipped (events).
        frames_missed: frames missing according to the sequence (sum of the gaps).
        bytes_discarded: bytes that belonged to no accepted or refused frame.
    """

    frames_ok: int = 0
    frames_bad: int = 0
    crc_errors: int = 0
    format_errors: int = 0
    value_errors: int = 0
    status_errors: int = 0
    stuck: int = 0
    seq_gaps: int = 0
    frames_missed: int = 0
    bytes_discarded: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class GyroReceiver:
    """Byte- or chunk-fed frame parser with resynchronisation, checks and counted losses.

    Args:
        sink: called with each accepted yaw delta (signed BA64); returns its cycle cost. The
            device passes ``FixedOdometry.add_gyro_delta``.
        yaw_axis: gyro axis used as yaw (0 x, 1 y, 2 z).

    Attributes:
        counters: :class:`GyroCounters`.
        last_frame: the last CRC-valid frame (accepted or refused), or ``None``.
        status_fault: the last CRC-valid frame had the yaw gyro's valid bit clear.
        bad_latched: a frame was refused since :meth:`clear_latched`.
        gap_latched: a sequence gap was seen since :meth:`clear_latched`.
    """

    def __init__(self, sink: Sink | None = None, yaw_axis: int = 2) -> None:
        if yaw_axis not in (0, 1, 2):
            raise ValueError(f"yaw_axis must be 0, 1 or 2, got {yaw_axis!r}")
        self._sink = sink
        self._yaw_field = 1 + yaw_axis  # in _FIELDS
        self._yaw_bit = 1 << yaw_axis
        self._buf = bytearray(FRAME_SIZE)
        self._n = 0
        self._crc = INIT
        self._last_seq: int | None = None
        self._hunted = 0
        self.counters = GyroCounters()
        self._last_raw: bytes | None = None
        self.status_fault = False
        self.bad_latched = False
        self.gap_latched = False
        #: What the last :meth:`feed_chunk` did, for its cost: (bytes skipped while hunting,
        #: bytes through the byte path, whole frames, whole-frame CRC misses, their cycles).
        self.chunk_terms = (0, 0, 0, 0, 0)

    @property
    def buffered(self) -> int:
        """Bytes of a possible frame held, waiting for the rest."""
        return self._n

    def clear_latched(self) -> None:
        """Clear the latched flags (after a pose carrying them was queued)."""
        self.bad_latched = False
        self.gap_latched = False

    def flags(self) -> int:
        """The status-word flags this receiver owns: GYRO_FRAME_BAD and GYRO_SEQ_GAP (latched),
        GYRO_STATUS (the last CRC-valid frame's yaw gyro was not valid)."""
        bits = 0
        if self.bad_latched:
            bits |= _FRAME_BAD
        if self.gap_latched:
            bits |= _SEQ_GAP
        if self.status_fault:
            bits |= _STATUS
        return bits

    # ---- the two feeding paths -------------------------------------------------------------

    def feed_byte(self, byte: int) -> int:
        """RXNE handler path: take one received byte; return the cycles this took."""
        hunted = self._hunted
        extra = self._consume(byte & 0xFF)
        base = _RX_HUNT if self._hunted != hunted else _RX_COLLECT
        return base + extra

    def feed_chunk(self, data: bytes | bytearray | memoryview) -> int:
        """DMA + IDLE-line handler path: take a received chunk; return the cycles this took.

        Gives exactly the frames, counters and flags that feeding the bytes one by one gives,
        by the C core's two short cuts (``opws_gyro_feed``): garbage while hunting is skipped
        at once, and a whole frame that starts where the parser is hunting, with the right CRC,
        is taken in one piece (:func:`crc32_mpeg2_fast` for its CRC); every other byte goes
        through the byte path. The cycles are the C's for each of these steps (``_costs``).
        The bytes inside a frame (after its header) are taken here in one run
        (:meth:`_collect`), with the cycles and state their bytes one by one would give.
        """
        data = bytes(data)
        extra = 0
        skipped = by_byte = whole = misses = 0
        consume = self._consume
        n = len(data)
        i = 0
        while i < n:
            if self._n == 0:
                j = data.find(0xFE, i)
                if j < 0:
                    j = n
                if j > i:
                    k = j - i
                    skipped += k
                    self._hunted += k
                    self.counters.bytes_discarded += k
                    i = j
                if n - i >= FRAME_SIZE and data.startswith(HEADER, i):
                    fields = _FIELDS.unpack_from(data, i)
                    if crc32_mpeg2_fast(data[i : i + CRC_SPAN]) == fields[_F_CRC]:
                        self._hunted += 4
                        extra += _FRAME_CHECK + self._check(data[i : i + FRAME_SIZE], fields)
                        whole += 1
                        i += FRAME_SIZE
                        continue
                    misses += 1
                if i >= n:
                    break
            elif self._n >= 4:
                # Inside a frame every byte is RX_COLLECT: the bytes up to its end at once.
                k = min(FRAME_SIZE - self._n, n - i)
                extra += self._collect(data, i, k) + k * _RX_COLLECT
                by_byte += k
                i += k
                continue
            hunted = self._hunted
            extra += consume(data[i])
            extra += _RX_HUNT if self._hunted != hunted else _RX_COLLECT
            by_byte += 1
            i += 1
        self.chunk_terms = (skipped, by_byte, whole, misses, extra)
        return (
            _CHUNK_BASE
            + skipped * _CHUNK_SKIP
            + by_byte * _CHUNK_CALL
            + whole * _CHUNK_FRAME
            + misses * _CHUNK_CRC_MISS
            + extra
        )

    # ---- the state machine -----------------------------------------------------------------

    def _consume(self, byte: int) -> int:
        """Advance the parser by one byte; return the frame-level cycles beyond the byte path."""
        n = self._n
        buf = self._buf
        if n < 4:
            self._hunted += 1
            if byte == HEADER[n]:
                buf[n] = byte
                n += 1
                self._n = n
                if n == 4:
                    self._crc = _CRC_AFTER_HEADER
            else:
                restart = byte == HEADER[0]
                self.counters.bytes_discarded += n + (0 if restart else 1)
                if restart:
                    buf[0] = byte
                self._n = 1 if restart else 0
            return 0
        buf[n] = byte
        if n < CRC_SPAN:
            crc = self._crc
            self._crc = ((crc << 8) & 0xFFFFFFFF) ^ TABLE[((crc >> 24) ^ byte) & 0xFF]
        n += 1
        if n < FRAME_SIZE:
            self._n = n
            return 0
        return _FRAME_CHECK + self._complete()

    def _collect(self, data: bytes, at: int, k: int) -> int:
        """What :meth:`_consume` does with ``data[at : at + k]`` inside a frame (after its
        header, up to its end): the bytes into the buffer, those before the CRC field into
        the CRC register; the 36th byte's frame-level cycles when it is among them."""
        n = self._n
        self._buf[n : n + k] = data[at : at + k]
        crc_bytes = min(n + k, CRC_SPAN) - n
        if crc_bytes > 0:
            self._crc = crc32_mpeg2_run(data[at : at + crc_bytes], self._crc)
        n += k
        if n < FRAME_SIZE:
            self._n = n
            return 0
        return _FRAME_CHECK + self._complete()

    @property
    def last_frame(self) -> GyroFrame | None:
        """The last CRC-valid frame (accepted or refused), or ``None``."""
        raw = self._last_raw
        return None if raw is None else decode_frame(raw)

    def _complete(self) -> int:
        """The 36th byte of the byte path: the CRC, then :meth:`_check`; cycles beyond it."""
        buf = self._buf
        if _word(buf, 32) != self._crc:
            return self._refuse(FrameFault.CRC, _REFUSE["crc"]) + self._resync()
        raw = bytes(buf)
        return self._check(raw, _FIELDS.unpack(raw))

    def _check(self, raw: bytes, fields: tuple[int, ...]) -> int:
        """Take a CRC-valid frame (its bytes and :data:`_FIELDS`): refuse it or hand its yaw
        delta to the sink; returns the cycles beyond FRAME_CHECK."""
        self._n = 0
        self._last_raw = raw  # decoded when asked for (last_frame)
        status = fields[_F_STATUS]
        seq = fields[_F_SEQ]
        if status & 0x88 or seq & 0x80:
            return self._refuse(FrameFault.FORMAT, _REFUSE["format"])
        if seq == self._last_seq:
            return self._refuse(FrameFault.STUCK, _REFUSE["stuck"])
        self._advance_seq(seq)
        # An exponent of all ones (NaN/Inf) in any of the six float words.
        if (
            fields[1] & _EXP_ONES == _EXP_ONES
            or fields[2] & _EXP_ONES == _EXP_ONES
            or fields[3] & _EXP_ONES == _EXP_ONES
            or fields[4] & _EXP_ONES == _EXP_ONES
            or fields[5] & _EXP_ONES == _EXP_ONES
            or fields[6] & _EXP_ONES == _EXP_ONES
        ):
            return self._refuse(FrameFault.VALUE, _REFUSE["nan"])
        self.status_fault = not status & self._yaw_bit
        if self.status_fault:
            return self._refuse(FrameFault.STATUS, _REFUSE["status"])
        delta = f32_to_ba64(fields[self._yaw_field])
        if delta is None:
            return self._refuse(FrameFault.VALUE, _REFUSE["range"])
        self.counters.frames_ok += 1
        cycles = _FRAME_ACCEPT
        if self._sink is not None:
            cycles += self._sink(delta)
        return cycles

    def _advance_seq(self, seq: int) -> None:
        last = self._last_seq
        if last is not None and (seq - last) & 0x7F != 1:
            self.counters.seq_gaps += 1
            self.counters.frames_missed += ((seq - last) & 0x7F) - 1
            self.gap_latched = True
        self._last_seq = seq

    def _refuse(self, fault: FrameFault, cycles: int) -> int:
        """Count a refused frame; return the cycles of the refusing path (``cycles``)."""
        counters = self.counters
        name = _FAULT_COUNTER[fault]
        setattr(counters, name, getattr(counters, name) + 1)
        counters.frames_bad += 1
        self.bad_latched = True
        return cycles

    def _resync(self) -> int:
        """Hunt again from one byte after the false header, over the buffered bytes."""
        buf = self._buf
        start = FRAME_SIZE
        for j in range(1, FRAME_SIZE):
            k = min(4, FRAME_SIZE - j)
            if buf[j : j + k] == HEADER[:k]:
                start = j
                break
        kept = FRAME_SIZE - start
        self.counters.bytes_discarded += start
        buf[0:kept] = buf[start:FRAME_SIZE]
        self._n = kept
        crc_bytes = 0
        if kept >= 4:
            crc_bytes = min(kept, CRC_SPAN) - 4
            self._crc = crc32_mpeg2(buf[4 : 4 + crc_bytes], _CRC_AFTER_HEADER)
        return (
            _costs.RESYNC_BASE.cycles
            + kept * _costs.RESYNC_PER_KEPT.cycles
            + crc_bytes * _costs.RX_CRC_PER_BYTE.cycles
        )
