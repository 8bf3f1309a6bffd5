"""The configuration record in flash: two slots, each with magic, version, counter and CRC.

Slot image (little-endian, as the MCU stores it)::

    offset    size  field
    0         4     magic "OPWC" -- programmed LAST
    4         2     format version (1)
    6         2     number of entries N
    8         4     counter: +1 on every save (uint32)
    12        6*N   entries: parameter id (u16), raw value (i32)
    12+6N     4     CRC-32/MPEG-2 of bytes 0 .. 11+6N (magic included)

Erased flash reads 0xFF. A slot is valid when its magic, version, size and CRC are right and
every entry of a known parameter is in range (entries of unknown ids, written by a newer
firmware, are skipped; parameters missing from the slot take their defaults).

Loading takes the valid slot with the highest counter; with no valid slot it uses the defaults
and says so (``defaults=True``: the CONFIG_DEFAULTS status flag). Saving erases the other slot
(the older one, or the invalid one), programs bytes 4.. in order and the magic last.

Why a power cut cannot leave a corrupt configuration: until the last magic byte is
programmed the target slot has no valid magic, so the slot holding the previous configuration
(untouched by this save) still wins; once the magic is complete every byte before it is, so the
new slot is whole. A cut during the erase affects only the older slot: whatever it then holds,
it is either invalid or valid with the older counter, and the newer slot still wins.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Final

from firmware_model.firmware._crc import crc32_mpeg2
from firmware_model.firmware._errors import FirmwareError
from protocol.catalogue import PARAMS, PARAMS_BY_ID

MAGIC: Final = b"OPWC"
FORMAT_VERSION: Final = 1
#: Bytes reserved per slot (the C port's linker places two such areas in separate sectors).
SLOT_SIZE: Final = 256
ERASED: Final = 0xFF
_HEAD: Final = struct.Struct("<4sHHI")
_ENTRY: Final = struct.Struct("<Hi")
_CRC: Final = struct.Struct("<I")
MAX_ENTRIES: Final = (SLOT_SIZE - _HEAD.size - _CRC.size) // _ENTRY.size


@dataclass(frozen=True)
class SlotRecord:
    """A valid slot's content.

    Attributes:
        counter: save counter.
        values: raw value by parameter id (known parameters only).
        unknown_ids: ids in the slot this firmware does not know (skipped).
    """

    counter: int
    values: Mapping[int, int]
    unknown_ids: tuple[int, ...] = ()


@dataclass(frozen=True)
class Loaded:
    """The configuration chosen at boot.

    Attributes:
        values: raw value of every parameter, by id (defaults filled in).
        slot: index of the slot it came from, ``None`` when running on defaults.
        counter: that slot's counter (0 on defaults).
        defaults: no slot was valid (the CONFIG_DEFAULTS flag).
        missing: parameters absent from the slot, set to their defaults.
    """

    values: Mapping[int, int]
    slot: int | None
    counter: int
    defaults: bool
    missing: tuple[int, ...] = ()


@dataclass(frozen=True)
class SavePlan:
    """How to save: erase ``slot``, then program ``writes`` in order.

    Attributes:
        slot: index of the slot to erase and program.
        counter: the new record's counter.
        image: the complete slot image.
        writes: (offset, bytes) in programming order: the body, then the magic.
    """

    slot: int
    counter: int
    image: bytes
    writes: tuple[tuple[int, bytes], ...]


def encode_slot(values: Mapping[int, int], counter: int) -> bytes:
    """The slot image of ``values`` (raw by id, written in id order) with ``counter``.

    Raises:
        ValueError: an unknown id, an out-of-range value, too many entries, a bad counter.
    """
    if not 0 <= counter <= 0xFFFFFFFF:
        raise ValueError(f"counter must be a uint32, got {counter!r}")
    if len(values) > MAX_ENTRIES:
        raise ValueError(f"{len(values)} entries do not fit a slot (max {MAX_ENTRIES})")
    body = bytearray(_HEAD.pack(MAGIC, FORMAT_VERSION, len(values), counter))
    for pid in sorted(values):
        p = PARAMS_BY_ID.get(pid)
        if p is None:
            raise ValueError(f"unknown parameter id {pid}")
        if not p.check_raw(values[pid]):
            raise ValueError(f"{p.name}: expected {p.range_text()}, got raw {values[pid]!r}")
        body += _ENTRY.pack(pid, values[pid])
    return bytes(body) + _CRC.pack(crc32_mpeg2(body))


def decode_slot(slot: bytes | bytearray | memoryview) -> SlotRecord | None:
    """The record in a slot's bytes, or ``None`` if the slot is not valid (never raises)."""
    data = bytes(slot)
    if len(data) < _HEAD.size + _CRC.size:
        return None
    magic, version, count, counter = _HEAD.unpack_from(data)
    if magic != MAGIC or version != FORMAT_VERSION or count > MAX_ENTRIES:
        return None
    end = _HEAD.size + count * _ENTRY.size
    if end + _CRC.size > len(data):
        return None
    if crc32_mpeg2(data[:end]) != _CRC.unpack_from(data, end)[0]:
        return None
    values: dict[int, int] = {}
    unknown: list[int] = []
    for i in range(count):
        pid, raw = _ENTRY.unpack_from(data, _HEAD.size + i * _ENTRY.size)
        p = PARAMS_BY_ID.get(pid)
        if p is None:
            unknown.append(pid)
        elif pid in values or not p.check_raw(raw):
            return None
        else:
            values[pid] = raw
    return SlotRecord(counter, values, tuple(unknown))


def defaults() -> dict[int, int]:
    """Every parameter's default raw value, by id."""
    return {p.id: p.default for p in PARAMS}


def load(slots: Sequence[bytes | bytearray | memoryview]) -> Loaded:
    """The configuration to boot with: the valid slot with the highest counter, else defaults."""
    best: tuple[int, SlotRecord] | None = None
    for index, data in enumerate(slots):
        record = decode_slot(data)
        if record is not None and (best is None or record.counter > best[1].counter):
            best = (index, record)
    if best is None:
        return Loaded(defaults(), None, 0, True)
    index, record = best
    values = defaults()
    values.update(record.values)
    missing = tuple(pid for pid in values if pid not in record.values)
    return Loaded(values, index, record.counter, False, missing)


def plan_save(
    slots: Sequence[bytes | bytearray | memoryview], values: Mapping[int, int]
) -> SavePlan:
    """Where and what to program to save ``values`` next to what ``slots`` hold now.

    The target is the slot that does not hold the newest valid record; the counter is one above
    the highest valid counter.

    Raises:
        FirmwareError: the counter would pass 2^32 - 1 (after four billion saves).
        ValueError: ``values`` cannot be encoded (see :func:`encode_slot`).
    """
    records = [decode_slot(s) for s in slots]
    valid = [(r.counter, i) for i, r in enumerate(records) if r is not None]
    if valid:
        newest_counter, newest = max(valid)
        target = next(i for i in range(len(slots)) if i != newest)
        counter = newest_counter + 1
    else:
        target, counter = 0, 1
    if counter > 0xFFFFFFFF:
        raise FirmwareError("flash save counter exhausted")
    image = encode_slot(values, counter)
    writes = ((len(MAGIC), image[len(MAGIC) :]), (0, image[: len(MAGIC)]))
    return SavePlan(target, counter, image, writes)
