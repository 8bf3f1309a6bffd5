"""Bulk decoding of a whole capture with numpy: the same frames and counters as
:class:`~protocol.framing.StreamDecoder` fed the same bytes, at many times its speed.

The hunt is done for all sync positions at once: header checks and CRC-32 run vectorised over
every candidate of one length, then the greedy rule of the stream decoder (a candidate counts only
if it does not start inside an accepted frame; the first candidate still waiting for bytes stops
the hunt) is applied with sorted-array searches.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from protocol.catalogue import BY_TYPE, MAX_PAYLOAD, PROTOCOL_MAJOR, Message
from protocol.fields import STRUCT_CODES
from protocol.framing import CRC_SIZE, HEADER_SIZE, OVERHEAD, DecoderStats, Frame

_POLY_REFLECTED: Final = 0xEDB88320  # CRC-32/ISO-HDLC, reflected form of 0x04C11DB7


def _crc_table() -> NDArray[np.uint32]:
    table = np.zeros(256, dtype=np.uint32)
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ _POLY_REFLECTED if c & 1 else c >> 1
        table[i] = c
    return table


_TABLE: Final = _crc_table()


def _crc_table16(table: NDArray[np.uint32]) -> NDArray[np.uint32]:
    """The register after two byte steps from each 16-bit value with zero data: a CRC is
    linear, so one lookup here takes two bytes at once (``crc = T16[(crc ^ w) & 0xFFFF] ^
    (crc >> 16)`` for the little-endian pair ``w``)."""
    c = np.arange(1 << 16, dtype=np.uint32)
    for _ in range(2):
        c = table[c & np.uint32(0xFF)] ^ (c >> np.uint32(8))
    return c


_TABLE16: Final = _crc_table16(_TABLE)

_NUMPY_CODES: Final = {
    "B": "u1",
    "H": "<u2",
    "I": "<u4",
    "Q": "<u8",
    "b": "i1",
    "h": "<i2",
    "i": "<i4",
    "q": "<i8",
}


def _dtype(msg: Message) -> np.dtype[Any]:
    return np.dtype([(f.name, _NUMPY_CODES[STRUCT_CODES[f.kind]]) for f in msg.fields])


def _crc32_columns(columns: NDArray[np.uint8]) -> NDArray[np.uint32]:
    """CRC-32/ISO-HDLC of each column of a 2-D uint8 array (one message per column), a byte
    at a time (the reference of :func:`_crc32_rows`)."""
    crc = np.full(columns.shape[1], 0xFFFFFFFF, dtype=np.uint32)
    eight = np.uint32(8)
    for row in columns:
        crc = _TABLE[crc.astype(np.uint8) ^ row] ^ (crc >> eight)
    return crc ^ np.uint32(0xFFFFFFFF)


def _crc32_rows(rows: NDArray[np.uint8]) -> NDArray[np.uint32]:
    """CRC-32/ISO-HDLC of each row of a 2-D uint8 array (one message per row), two bytes per
    step (:data:`_TABLE16`): 1.3x the byte steps over 200 000 frames."""
    n, length = rows.shape
    crc = np.full(n, 0xFFFFFFFF, dtype=np.uint32)
    pairs = length // 2
    if pairs:
        words = np.ascontiguousarray(rows[:, : 2 * pairs]).view("<u2").T.copy()
        low, sixteen = np.uint32(0xFFFF), np.uint32(16)
        for w in words:
            crc = _TABLE16[(crc ^ w) & low] ^ (crc >> sixteen)
    if length % 2:
        crc = _TABLE[(crc ^ rows[:, -1]) & np.uint32(0xFF)] ^ (crc >> np.uint32(8))
    return crc ^ np.uint32(0xFFFFFFFF)


@dataclass
class Capture:
    """Result of :func:`decode_capture`.

    Attributes:
        stats: the counters a StreamDecoder would hold after the same bytes.
        pending: bytes at the end still waiting for the rest of a frame.
        offsets: byte offset of every decoded frame, in stream order.
        types: type id of every decoded frame, in stream order.
        seqs: sequence byte of every decoded frame.
        tables: per message name, a structured array of the raw fields of its frames in order,
            plus the matching indices into ``offsets``.
    """

    stats: DecoderStats
    pending: int
    offsets: NDArray[np.int64]
    types: NDArray[np.uint8]
    seqs: NDArray[np.uint8]
    tables: dict[str, tuple[NDArray[np.int64], NDArray[Any]]] = field(default_factory=dict)

    def column(self, name: str, field_name: str) -> NDArray[Any]:
        """One field of one message type as an array, scaled to SI where the field is scaled."""
        msg = _BY_NAME[name]
        f = next(f for f in msg.fields if f.name == field_name)
        if name not in self.tables:
            return np.zeros(0, dtype=np.float64 if f.scale is not None else np.int64)
        raw = self.tables[name][1][field_name]
        return raw * f.scale if f.scale is not None else raw.astype(np.int64)

    def frames(self) -> list[Frame]:
        """All frames as :class:`Frame` objects in stream order (slow; for tests and tools)."""
        out: list[Frame | None] = [None] * len(self.offsets)
        for name, (index, table) in self.tables.items():
            msg = _BY_NAME[name]
            for i, row in zip(index.tolist(), table.tolist(), strict=True):
                values = {
                    f.name: (r if f.scale is None else r * f.scale)
                    for f, r in zip(msg.fields, row, strict=True)
                }
                out[i] = Frame(name, int(self.seqs[i]), values)
        return [f for f in out if f is not None]


_BY_NAME: Final = {m.name: m for m in BY_TYPE.values()}
_DTYPES: Final = {m.type_id: _dtype(m) for m in BY_TYPE.values()}


def decode_capture(data: bytes | bytearray | memoryview, *, final: bool = True) -> Capture:
    """Decode a whole capture at once.

    Frames and counters equal those of a fresh :class:`~protocol.framing.StreamDecoder` fed
    ``data`` in one or many pieces, then (when ``final``, the default) flushed; with
    ``final=False``, ``pending`` equals the stream decoder's held-back byte count.
    """
    data = bytes(data)
    head = _decode_prefix(data)
    if not final or head.pending == 0:
        return head
    # Mirror StreamDecoder.flush: the first held-back byte is skipped, the rest decoded anew.
    start = len(data) - head.pending
    tail = decode_capture(data[start + 1 :], final=True)
    if data[start : start + 2] == b"\xa5\x5a":
        head.stats.truncated += 1
    return _join(head, tail, start + 1)


def _join(head: Capture, tail: Capture, shift: int) -> Capture:
    """``head`` followed by ``tail``, whose offsets start ``shift`` bytes into the data."""
    stats = head.stats
    for name, value in tail.stats.as_dict().items():
        if name != "bytes_in":
            setattr(stats, name, getattr(stats, name) + value)
    stats.bytes_skipped += 1
    count = len(head.offsets)
    tables = dict(head.tables)
    for name, (index, table) in tail.tables.items():
        if name in tables:
            old_index, old_table = tables[name]
            tables[name] = (
                np.concatenate([old_index, index + count]),
                np.concatenate([old_table, table]),
            )
        else:
            tables[name] = (index + count, table)
    return Capture(
        stats,
        tail.pending,
        np.concatenate([head.offsets, tail.offsets + shift]),
        np.concatenate([head.types, tail.types]),
        np.concatenate([head.seqs, tail.seqs]),
        tables,
    )


def _distinct(values: NDArray[Any]) -> list[int]:
    """The distinct values, ascending (``np.unique`` imports ``numpy.ma`` on its first call,
    about 30 ms inside the first decoding of a process; a capture has few distinct lengths
    and types)."""
    return sorted(set(values.tolist()))


def _decode_prefix(data: bytes) -> Capture:
    """Everything a stream decoder settles before it has to wait for more bytes."""
    buf = np.frombuffer(data, dtype=np.uint8)
    n = len(buf)
    stats = DecoderStats(bytes_in=n)
    empty_i = np.zeros(0, dtype=np.int64)
    if n < 2:
        pending = 1 if n == 1 and buf[0] == 0xA5 else 0
        stats.bytes_skipped = n - pending
        return Capture(stats, pending, empty_i, np.zeros(0, np.uint8), np.zeros(0, np.uint8))

    first = np.flatnonzero(buf[:-1] == 0xA5)
    cand = first[buf[first + 1] == 0x5A].astype(np.int64)
    has_len = cand + 4 <= n
    length = np.full(len(cand), -1, dtype=np.int64)
    length[has_len] = buf[cand[has_len] + 3]
    oversize = has_len & (length > MAX_PAYLOAD)
    end = cand + OVERHEAD + length
    complete = has_len & ~oversize & (end <= n)
    waiting = ~has_len | (has_len & ~oversize & (end > n))

    crc_ok = np.zeros(len(cand), dtype=bool)
    for ln in _distinct(length[complete]):
        sel = np.flatnonzero(complete & (length == ln))
        span = HEADER_SIZE + ln
        starts = cand[sel]
        rows = sliding_window_view(buf, span + CRC_SIZE)[starts]  # a copy, one frame a row
        stored_crc = np.ascontiguousarray(rows[:, span:]).view("<u4").reshape(-1)
        crc_ok[sel] = _crc32_rows(rows[:, :span]) == stored_crc

    # Greedy acceptance in stream order: a valid candidate is taken unless it starts inside the
    # frame taken before it. Overlaps of two CRC-valid frames are rare; resolve them in a loop.
    valid = np.flatnonzero(crc_ok)
    v_start, v_end = cand[valid], end[valid]
    if len(valid) > 1 and np.any(v_start[1:] < v_end[:-1]):
        keep: list[int] = []
        last_end = -1
        for k, (s, e) in enumerate(zip(v_start.tolist(), v_end.tolist(), strict=True)):
            if s >= last_end:
                keep.append(k)
                last_end = e
        valid = valid[keep]
        v_start, v_end = cand[valid], end[valid]

    # A candidate lies strictly inside an accepted frame when the last accepted candidate up
    # to it (candidates are in stream order) is another one whose frame it starts before the
    # end of: one running maximum instead of a search per candidate.
    index = np.arange(len(cand), dtype=np.int64)
    prior = np.full(len(cand), -1, dtype=np.int64)
    prior[valid] = valid
    np.maximum.accumulate(prior, out=prior)
    examined = ~((prior >= 0) & (cand < end[np.maximum(prior, 0)]) & (prior != index))
    # The first examined candidate still waiting for bytes stops the hunt there.
    stop_hits = np.flatnonzero(examined & waiting)
    stop = int(cand[stop_hits[0]]) if len(stop_hits) else n
    if len(stop_hits):
        accepted_mask = v_start < stop
        valid, v_start, v_end = valid[accepted_mask], v_start[accepted_mask], v_end[accepted_mask]
        examined &= cand < stop

    stats.oversize = int(np.count_nonzero(examined & oversize))
    stats.crc_errors = int(np.count_nonzero(examined & complete & ~crc_ok))

    if len(stop_hits):
        pending = n - stop
    else:
        # No frame waiting: a last byte A5 that is not inside an accepted frame is held back.
        last = n - 1
        tail_free = len(v_end) == 0 or int(v_end[-1]) <= last
        pending = 1 if buf[last] == 0xA5 and tail_free else 0

    version = buf[v_start + 2]
    type_id = buf[v_start + 4]
    v_len = length[valid]
    known = np.isin(type_id, np.array(sorted(BY_TYPE), dtype=np.uint8))
    min_size = np.zeros(256, dtype=np.int64)
    for tid, msg in BY_TYPE.items():
        min_size[tid] = msg.size
    right_version = version == PROTOCOL_MAJOR
    long_enough = v_len >= min_size[type_id]
    good = right_version & known & long_enough
    stats.bad_version = int(np.count_nonzero(~right_version))
    stats.unknown_type = int(np.count_nonzero(right_version & ~known))
    stats.bad_length = int(np.count_nonzero(right_version & known & ~long_enough))
    consumed = int(np.sum(v_end - v_start))
    stats.bytes_skipped = n - pending - consumed

    g_start = v_start[good]
    g_type = type_id[good]
    capture = Capture(stats, pending, g_start, g_type, buf[g_start + 5].copy())
    stats.frames = len(g_start)
    for tid in _distinct(g_type):
        index = np.flatnonzero(g_type == tid).astype(np.int64)
        dtype = _DTYPES[tid]
        if dtype.itemsize == 0:
            table = np.zeros(len(index), dtype=dtype)
        else:
            rows = sliding_window_view(buf, dtype.itemsize)[g_start[index] + HEADER_SIZE]
            table = np.ascontiguousarray(rows).view(dtype).reshape(-1)
        capture.tables[BY_TYPE[tid].name] = (index, table)
    return capture
