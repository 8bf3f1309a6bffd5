"""Serial framing: encode, decode one frame, and the incremental stream decoder.

Frame layout (all multi-byte fields little-endian)::

    offset  size  field
    0       2     sync        A5 5A
    2       1     version     PROTOCOL_MAJOR (1)
    3       1     length      payload length L, 0..MAX_PAYLOAD (64)
    4       1     type        message type id
    5       1     seq         sender's frame counter (a request's seq is echoed in its reply)
    6       L     payload     the message's fields
    6+L     4     crc         CRC-32/ISO-HDLC (zlib) over bytes 0 .. 5+L

A decoder that meets a sync whose frame fails any check skips one byte and hunts again from the
byte after the false sync, so it never skips past a good frame.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, Final, NamedTuple

from protocol.catalogue import BY_TYPE, MAX_PAYLOAD, PROTOCOL_MAJOR, Message, message
from protocol.errors import CrcError, FrameError
from protocol.fields import Number, raw_values

SYNC: Final = b"\xa5\x5a"
HEADER_SIZE: Final = 6
CRC_SIZE: Final = 4
OVERHEAD: Final = HEADER_SIZE + CRC_SIZE
MAX_FRAME: Final = OVERHEAD + MAX_PAYLOAD

_HEADER: Final = struct.Struct("<2sBBBB")
_CRC: Final = struct.Struct("<I")


class Frame(NamedTuple):
    """One decoded frame.

    Attributes:
        type: message name (see :data:`protocol.catalogue.MESSAGES`).
        seq: the frame's sequence byte.
        fields: field name -> value; scaled fields in SI units (float), others int.
    """

    type: str
    seq: int
    fields: dict[str, Number]

    def to_dict(self) -> dict[str, Any]:
        """The JSON form used by test vectors and ``opws decode --json``."""
        return {"type": self.type, "seq": self.seq, "fields": dict(self.fields)}


def crc32(data: bytes | bytearray | memoryview) -> int:
    """CRC-32/ISO-HDLC: poly 0x04C11DB7 reflected, init and xorout 0xFFFFFFFF.

    The zlib/Ethernet CRC; check value of ``b"123456789"`` is 0xCBF43926.
    """
    return zlib.crc32(data)


def _values_to_raw(msg: Message, values: Mapping[str, Any], scaled: bool) -> list[int]:
    missing = [f.name for f in msg.fields if f.name not in values]
    extra = [k for k in values if k not in msg.field_names]
    if missing or extra:
        raise ValueError(
            f"{msg.name}: fields {list(msg.field_names)} expected"
            + (f"; missing {missing}" if missing else "")
            + (f"; unknown {extra}" if extra else "")
        )
    return raw_values(msg.fields, values, scaled, msg.name)


def encode(
    name: str, fields: Mapping[str, Number] | None = None, seq: int = 0, *, scaled: bool = True
) -> bytes:
    """Encode one frame.

    Args:
        name: message name.
        fields: every field of the message; SI values when ``scaled`` (the default), else raw
            integers.
        seq: sequence byte, 0..255.
        scaled: whether ``fields`` holds SI values (True) or raw integers (False).

    Raises:
        ValueError: unknown message, missing or unknown field names, ``seq`` out of range.
        FieldRangeError: a value outside its field's range (also a ValueError).
    """
    msg = message(name)
    if not 0 <= seq <= 255:
        raise ValueError(f"{name}.seq: expected 0..255, got {seq!r}")
    raw = _values_to_raw(msg, fields or {}, scaled)
    return encode_raw_payload(msg.type_id, msg.struct.pack(*raw), seq)


def encode_raw_payload(type_id: int, payload: bytes, seq: int = 0) -> bytes:
    """Frame an already packed payload (no field checks; used by firmware and tests)."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload: expected at most {MAX_PAYLOAD} bytes, got {len(payload)}")
    head = _HEADER.pack(SYNC, PROTOCOL_MAJOR, len(payload), type_id, seq) + payload
    return head + _CRC.pack(zlib.crc32(head))


def decode_payload(msg: Message, payload: bytes | bytearray | memoryview) -> dict[str, Number]:
    """Field values of a payload (extra bytes of a newer minor version are ignored)."""
    raw = msg.struct.unpack_from(payload, 0)
    return {
        f.name: (r if f.scale is None else r * f.scale)
        for f, r in zip(msg.fields, raw, strict=True)
    }


def decode(data: bytes | bytearray | memoryview) -> Frame:
    """Decode exactly one frame.

    Raises:
        FrameError: not a frame of this protocol version, wrong length, unknown type.
        CrcError: the CRC does not match.
    """
    data = bytes(data)
    if len(data) < OVERHEAD or data[:2] != SYNC:
        raise FrameError(f"not a frame: expected sync A5 5A and at least {OVERHEAD} bytes")
    _sync, version, length, type_id, seq = _HEADER.unpack_from(data)
    if length > MAX_PAYLOAD:
        raise FrameError(f"length {length} above the maximum {MAX_PAYLOAD}")
    if len(data) != OVERHEAD + length:
        raise FrameError(f"frame of {len(data)} bytes, header says {OVERHEAD + length}")
    (crc,) = _CRC.unpack_from(data, HEADER_SIZE + length)
    if zlib.crc32(data[: HEADER_SIZE + length]) != crc:
        raise CrcError("CRC mismatch")
    if version != PROTOCOL_MAJOR:
        raise FrameError(f"protocol version {version}, this decoder speaks {PROTOCOL_MAJOR}")
    msg = BY_TYPE.get(type_id)
    if msg is None:
        raise FrameError(f"unknown message type 0x{type_id:02X}")
    if length < msg.size:
        raise FrameError(f"{msg.name}: payload of {length} bytes, expected {msg.size}")
    return Frame(msg.name, seq, decode_payload(msg, data[HEADER_SIZE:]))


@dataclass
class DecoderStats:
    """Fault counters of a stream decoder.

    Attributes:
        bytes_in: bytes fed.
        frames: frames decoded and returned.
        bytes_skipped: bytes that belonged to no CRC-valid frame (garbage, false syncs).
        crc_errors: candidate frames (sync and length plausible) whose CRC failed.
        oversize: syncs followed by a length byte above MAX_PAYLOAD.
        bad_version: CRC-valid frames of another major protocol version (skipped whole).
        unknown_type: CRC-valid frames of a type this decoder does not know (skipped whole).
        bad_length: CRC-valid frames shorter than their type needs (skipped whole).
        truncated: candidates still incomplete when the input ended (see ``flush``).
    """

    bytes_in: int = 0
    frames: int = 0
    bytes_skipped: int = 0
    crc_errors: int = 0
    oversize: int = 0
    bad_version: int = 0
    unknown_type: int = 0
    bad_length: int = 0
    truncated: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)

    @property
    def faults(self) -> int:
        """Total of the fault counters (frames and bytes_in excluded)."""
        return (
            self.crc_errors
            + self.oversize
            + self.bad_version
            + self.unknown_type
            + self.bad_length
            + self.truncated
        )


class _Layout(NamedTuple):
    name: str
    unpack_from: Any
    fields: tuple[tuple[str, float | None], ...]
    size: int


_LAYOUTS: Final[dict[int, _Layout]] = {
    m.type_id: _Layout(
        m.name, m.struct.unpack_from, tuple((f.name, f.scale) for f in m.fields), m.size
    )
    for m in BY_TYPE.values()
}


class StreamDecoder:
    """Incremental decoder: feed bytes in any split, get frames and counted faults.

    It never raises on input bytes, accepts no frame whose CRC fails, and after a false start
    resumes the hunt one byte after the false sync, so no good frame is ever skipped. At most
    ``MAX_FRAME - 1`` bytes are held back waiting for the rest of a frame.

    Example:
        >>> dec = StreamDecoder()
        >>> frames = dec.feed(data)
        >>> dec.stats.crc_errors
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.stats = DecoderStats()

    @property
    def pending(self) -> int:
        """Bytes held back waiting for the rest of a possible frame."""
        return len(self._buf)

    def reset(self) -> None:
        """Drop held-back bytes (e.g. after a reconnect); counters are kept."""
        self._buf.clear()

    def flush(self) -> list[Frame]:
        """End of input: decode what the held-back bytes still hold.

        No more bytes will come, so the candidate the decoder waits on is truncated: it is
        counted, its first byte skipped, and the hunt goes on through the rest. Call it at the
        end of a file; a live link never needs it (the next bytes settle every candidate).
        """
        out: list[Frame] = []
        buf = self._buf
        while buf:
            if buf[:2] == SYNC:
                self.stats.truncated += 1
            del buf[:1]
            self.stats.bytes_skipped += 1
            out += self.feed(b"")
        return out

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Take more bytes; return the frames they complete, in order."""
        buf = self._buf
        buf += data
        stats = self.stats
        stats.bytes_in += len(data)
        out: list[Frame] = []
        append = out.append
        n = len(buf)
        view = memoryview(buf)
        find = buf.find
        crc = zlib.crc32
        unpack_crc = _CRC.unpack_from
        layouts = _LAYOUTS
        i = 0
        skipped = 0
        try:
            while True:
                j = find(SYNC, i)
                if j < 0:
                    # Keep a trailing first sync byte: its partner may come next.
                    keep = 1 if n > i and buf[n - 1] == 0xA5 else 0
                    skipped += n - i - keep
                    i = n - keep
                    break
                skipped += j - i
                if n - j < 4:
                    i = j
                    break
                length = buf[j + 3]
                if length > MAX_PAYLOAD:
                    stats.oversize += 1
                    skipped += 1
                    i = j + 1
                    continue
                end = j + OVERHEAD + length
                if end > n:
                    i = j
                    break
                if crc(view[j : end - CRC_SIZE]) != unpack_crc(buf, end - CRC_SIZE)[0]:
                    stats.crc_errors += 1
                    skipped += 1
                    i = j + 1
                    continue
                i = end
                if buf[j + 2] != PROTOCOL_MAJOR:
                    stats.bad_version += 1
                    continue
                layout = layouts.get(buf[j + 4])
                if layout is None:
                    stats.unknown_type += 1
                    continue
                if length < layout.size:
                    stats.bad_length += 1
                    continue
                raw = layout.unpack_from(buf, j + HEADER_SIZE)
                values = {
                    name: (r if scale is None else r * scale)
                    for (name, scale), r in zip(layout.fields, raw)  # noqa: B905 - same length
                }
                append(Frame(layout.name, buf[j + 5], values))
        finally:
            view.release()
        stats.bytes_skipped += skipped
        stats.frames += len(out)
        del buf[:i]
        return out
