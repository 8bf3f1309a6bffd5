"""The host link's byte layouts on the device side: CRC-32/ISO-HDLC, frames, CAN payloads.

The layouts are those of ``protocol.catalogue`` (the shared definition: the same struct formats
and type ids); the device never decodes with ``protocol.framing``. Receiving uses the
integer table below one byte at a time (:mod:`._reqparser`). Transmitting packs the raw
integers little-endian into the catalogue's layout and frames them as
``protocol.framing.encode_raw_payload`` does (sync, version, length, type, seq, payload, CRC-32
of zlib; a stream frame's header and payload in one struct): the C port writes the same bytes
with ``memcpy`` of the packed struct and the table of :data:`HDLC_TABLE` (or the STM32 CRC
unit with bit reversal).

CRC-32/ISO-HDLC (PROTOCOL.md section 3): polynomial 0x04C11DB7 reflected (0xEDB88320), initial
value and final XOR 0xFFFFFFFF; check value of ``b"123456789"`` 0xCBF43926.
"""

from __future__ import annotations

import struct
import zlib
from typing import Final

from protocol.can import CAN_BY_NAME, CanMessage
from protocol.catalogue import BY_NAME, PROTOCOL_MAJOR, Message
from protocol.framing import encode_raw_payload

POLY_REFLECTED: Final = 0xEDB88320
CRC_INIT: Final = 0xFFFFFFFF
CRC_XOROUT: Final = 0xFFFFFFFF
SYNC0: Final = 0xA5
SYNC1: Final = 0x5A
VERSION: Final = PROTOCOL_MAJOR
HEADER_BYTES: Final = 6
CRC_BYTES: Final = 4


def _build_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ POLY_REFLECTED if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


#: LSB-first table: ``crc = HDLC_TABLE[(crc ^ byte) & 0xFF] ^ (crc >> 8)`` (a const uint32_t[256]).
HDLC_TABLE: Final[tuple[int, ...]] = _build_table()


def crc32_hdlc(data: bytes | bytearray, crc: int = CRC_INIT) -> int:
    """The CRC register after ``data`` (no final XOR); ``^ 0xFFFFFFFF`` gives the CRC."""
    table = HDLC_TABLE
    for byte in data:
        crc = table[(crc ^ byte) & 0xFF] ^ (crc >> 8)
    return crc


# ---- serial messages -----------------------------------------------------------------------

POSE: Final = BY_NAME["pose"]
VELOCITY: Final = BY_NAME["velocity"]
RAW: Final = BY_NAME["raw"]
ACK: Final = BY_NAME["ack"]
NACK: Final = BY_NAME["nack"]
PONG: Final = BY_NAME["pong"]
INFO: Final = BY_NAME["info"]
CONFIG_VALUE: Final = BY_NAME["config_value"]

_CRC_PACK: Final = struct.Struct("<I").pack


def _frame_struct(msg: Message) -> struct.Struct:
    """A whole frame but its CRC in one struct: sync, version, length, type, seq (six bytes),
    then ``msg``'s payload fields."""
    return struct.Struct("<6B" + msg.struct.format.lstrip("<"))


_POSE_FRAME: Final = _frame_struct(POSE).pack
_VELOCITY_FRAME: Final = _frame_struct(VELOCITY).pack
_RAW_FRAME: Final = _frame_struct(RAW).pack
_POSE_LEN: Final = POSE.struct.size
_VELOCITY_LEN: Final = VELOCITY.struct.size
_RAW_LEN: Final = RAW.struct.size
_POSE_TYPE: Final = POSE.type_id
_VELOCITY_TYPE: Final = VELOCITY.type_id
_RAW_TYPE: Final = RAW.type_id


def frame(type_id: int, payload: bytes, seq: int) -> bytes:
    """One serial frame: ``A5 5A 01 L type seq payload crc32``."""
    return encode_raw_payload(type_id, payload, seq & 0xFF)


def pose_frame(
    seq: int, pose_seq: int, t_us: int, status: int, x_um: int, y_um: int, heading: int
) -> bytes:
    """The ``pose`` frame (raw integers, already wrapped to their field types): the bytes of
    :func:`frame` of its payload, packed at once."""
    head = _POSE_FRAME(
        SYNC0, SYNC1, VERSION, _POSE_LEN, _POSE_TYPE, seq & 0xFF,
        pose_seq, t_us, status, x_um, y_um, heading,
    )  # fmt: skip
    return head + _CRC_PACK(zlib.crc32(head))


def velocity_frame(seq: int, pose_seq: int, vx: int, vy: int, omega: int) -> bytes:
    """The ``velocity`` frame (um/s, um/s, urad/s)."""
    head = _VELOCITY_FRAME(
        SYNC0, SYNC1, VERSION, _VELOCITY_LEN, _VELOCITY_TYPE, seq & 0xFF, pose_seq, vx, vy, omega
    )
    return head + _CRC_PACK(zlib.crc32(head))


def raw_frame(
    seq: int, pose_seq: int, cx: int, cy: int, gyro: int, ok: int, bad: int, illegal: int
) -> bytes:
    """The ``raw`` frame."""
    head = _RAW_FRAME(
        SYNC0, SYNC1, VERSION, _RAW_LEN, _RAW_TYPE, seq & 0xFF,
        pose_seq, cx, cy, gyro, ok, bad, illegal,
    )  # fmt: skip
    return head + _CRC_PACK(zlib.crc32(head))


# ---- CAN ------------------------------------------------------------------------------------


def _packer(msg: CanMessage) -> struct.Struct | None:
    codes = {"u8": "B", "u16": "H", "u32": "I", "i8": "b", "i16": "h", "i32": "i"}
    if any(f.kind not in codes for f in msg.fields):
        return None
    return struct.Struct("<" + "".join(codes[f.kind] for f in msg.fields))


_CAN_OFFSET: Final = {m.name: m.offset for m in CAN_BY_NAME.values()}
_POSE_A: Final = _packer(CAN_BY_NAME["pose_a"])
_POSE_C: Final = _packer(CAN_BY_NAME["pose_c"])
_VEL: Final = _packer(CAN_BY_NAME["velocity"])
_GYRO: Final = _packer(CAN_BY_NAME["raw_gyro"])
_SYNC: Final = _packer(CAN_BY_NAME["pose_sync"])
_COUNTS: Final = _packer(CAN_BY_NAME["raw_counts"])
assert _POSE_A and _POSE_C and _VEL and _GYRO and _SYNC and _COUNTS  # no 24-bit field in these

OFF_POSE_A: Final = _CAN_OFFSET["pose_a"]
OFF_POSE_B: Final = _CAN_OFFSET["pose_b"]
OFF_POSE_C: Final = _CAN_OFFSET["pose_c"]
OFF_VELOCITY: Final = _CAN_OFFSET["velocity"]
OFF_RAW_ENC: Final = _CAN_OFFSET["raw_enc"]
OFF_RAW_GYRO: Final = _CAN_OFFSET["raw_gyro"]
OFF_POSE_SYNC: Final = _CAN_OFFSET["pose_sync"]
OFF_RAW_COUNTS: Final = _CAN_OFFSET["raw_counts"]
OFF_TUNNEL_TO_HOST: Final = _CAN_OFFSET["tunnel_to_host"]
OFF_TUNNEL_TO_DEVICE: Final = _CAN_OFFSET["tunnel_to_device"]


def _i24(value: int) -> bytes:
    return (value & 0xFFFFFF).to_bytes(3, "little")


def can_pose_frames(
    pose_seq: int, t_us: int, status: int, x_um: int, y_um: int, heading: int
) -> tuple[bytes, bytes, bytes]:
    """Data of ``pose_a``, ``pose_b``, ``pose_c``: low byte of pose_seq, low 24 bits of t_us."""
    seq = pose_seq & 0xFF
    a = _POSE_A.pack(seq, x_um, status)  # type: ignore[union-attr]
    b = bytes((seq,)) + y_um.to_bytes(4, "little", signed=True) + _i24(t_us)
    c = _POSE_C.pack(seq, heading)  # type: ignore[union-attr]
    return a, b, c


def can_pose_sync(pose_seq: int, t_us: int) -> bytes:
    """Data of ``pose_sync``: the full 32-bit pose_seq and t_us."""
    return _SYNC.pack(pose_seq, t_us)  # type: ignore[union-attr]


#: A value in um/s (urad/s) outside these is clamped by :func:`mm_from_um` (VALUE_CLAMPED).
MM_CLAMP_LO_UM: Final = -32_768_500
MM_CLAMP_HI_UM: Final = 32_767_500


def mm_from_um(value: int) -> int:
    """um/s (urad/s) -> int16 mm/s (mrad/s): round half up, saturate (SSAT #16); the value was
    clamped when it is below :data:`MM_CLAMP_LO_UM` or at or above :data:`MM_CLAMP_HI_UM`."""
    q = (value + 500) // 1000
    return -32768 if q < -32768 else 32767 if q > 32767 else q


def can_velocity(pose_seq: int, vx: int, vy: int, omega: int) -> bytes:
    """Data of the CAN ``velocity`` frame (1 mm/s, 1 mrad/s in int16)."""
    return _VEL.pack(  # type: ignore[union-attr]
        pose_seq & 0xFF, mm_from_um(vx), mm_from_um(vy), mm_from_um(omega)
    )


def can_raw(pose_seq: int, cx: int, cy: int, gyro: int) -> tuple[bytes, bytes]:
    """Data of ``raw_enc`` (low 24 bits of both counters) and ``raw_gyro``."""
    seq = pose_seq & 0xFF
    enc = bytes((seq,)) + _i24(cx) + _i24(cy)
    return enc, _GYRO.pack(seq, gyro)  # type: ignore[union-attr]


def can_raw_counts(pose_seq: int, ok: int, bad: int, illegal: int) -> bytes:
    """Data of ``raw_counts`` (each counter mod 2^16)."""
    return _COUNTS.pack(pose_seq & 0xFF, ok, bad, illegal)  # type: ignore[union-attr]
