"""CRC-32/MPEG-2, integer-only and table-driven (the gyro frame and the flash config slot).

Parameters (KVH DSP-1760 "Format A" frame CRC, tests/data/kvh-format-a-frame.json; crcmod
name ``crc-32-mpeg``): width 32, poly 0x04C11DB7, init 0xFFFFFFFF, no input or output
reflection, no final XOR. Check value of b"123456789": 0x0376E6E7.

The same CRC is what the STM32 CRC peripheral computes on 32-bit words (RM0090, "CRC
calculation unit"), so the C port may use the hardware for whole words.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Final

import crcmod.predefined

POLY: Final = 0x04C11DB7
INIT: Final = 0xFFFFFFFF


def _build_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 24
        for _ in range(8):
            crc = ((crc << 1) ^ POLY) if crc & 0x80000000 else crc << 1
            crc &= 0xFFFFFFFF
        table.append(crc)
    return tuple(table)


#: MSB-first table: ``TABLE[i]`` is the CRC register after shifting byte ``i`` through it.
TABLE: Final[tuple[int, ...]] = _build_table()


def crc32_mpeg2(data: Iterable[int], crc: int = INIT) -> int:
    """CRC-32/MPEG-2 of ``data`` (bytes or ints 0..255), starting from register ``crc``."""
    table = TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFFFFFF) ^ table[((crc >> 24) ^ byte) & 0xFF]
    return crc


#: The same CRC (initial register 0xFFFFFFFF) computed by crcmod's C extension: the model's
#: speed-up for whole frames; the C port uses :func:`crc32_mpeg2`'s table loop or the CRC unit.
crc32_mpeg2_fast = crcmod.predefined.mkCrcFun("crc-32-mpeg")

#: The same register update from any register ``crc``: the byte path's table steps over a run
#: of bytes at once (the chunk path inside a frame), by the same C extension.
crc32_mpeg2_run = crcmod.predefined.mkCrcFun("crc-32-mpeg")
