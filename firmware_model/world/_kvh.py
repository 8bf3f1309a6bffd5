"""KVH DSP-1760-style "Format A" frames, encoded vectorised (one row per frame).

Layout (36 bytes, big-endian; docs/world.md, and one real frame from a public KVH driver's unit
test in tests/data/kvh-format-a-frame.json):

====== ====== ===========================================================
offset size   content
====== ====== ===========================================================
0      4      header FE 81 FF 55
4      12     gyro x, y, z: float32 delta angles (rad) since the previous frame
16     12     accel x, y, z: float32 (g)
28     1      status: bit 0-2 gyro x/y/z valid, bit 4-6 accel x/y/z valid, bits 3, 7 = 0
29     1      sequence 0..127
30     2      temperature, int16 (degC)
32     4      CRC-32/MPEG-2 over bytes 0..31 (poly 0x04C11DB7, init 0xFFFFFFFF, no
              reflection, no final XOR; crcmod ``crc-32-mpeg``)
====== ====== ===========================================================
"""

from __future__ import annotations

import struct

import crcmod.predefined
import numpy as np
import numpy.typing as npt

FRAME_BYTES = 36
HEADER = bytes.fromhex("FE81FF55")
#: Status with every gyro and accelerometer axis valid.
STATUS_OK = 0x77
#: Status reporting the z gyro as invalid (a sensor fault).
STATUS_GYRO_Z_FAULT = 0x73

# The CRC table comes from crcmod's definition of CRC-32/MPEG-2, so the polynomial is crcmod's.
_TABLE = np.array(crcmod.predefined.Crc("crc-32-mpeg").table, dtype=np.uint32)
_CRC = crcmod.predefined.mkCrcFun("crc-32-mpeg")
_BODY = struct.Struct(">4s6fBBh")
_CRC_WORD = struct.Struct(">I")
#: Below this many frames the per-frame path (struct + crcmod's C CRC) is faster than numpy.
_SCALAR_MAX = 24

U8 = npt.NDArray[np.uint8]


#: Rows of m bytes -> (the CRC of m zero bytes, the (m, 256) table of what byte value v at
#: position p adds to a row's CRC), built when first needed.
_POSITION_TABLES: dict[int, tuple[int, npt.NDArray[np.uint32]]] = {}


def _position_tables(m: int) -> tuple[int, npt.NDArray[np.uint32]]:
    """The CRC is linear over GF(2) in the initial value and the bytes: a row's CRC is the
    CRC of m zero bytes XOR, for every position p, what byte ``row[p]`` alone (initial value
    0) gives, i.e. ``_TABLE[v]`` shifted through the m - 1 - p zero bytes after it."""
    if m not in _POSITION_TABLES:
        table = np.zeros((max(m, 1), 256), np.uint32)
        contrib = _TABLE.copy()  # byte v last, initial value 0
        for p in range(m - 1, -1, -1):
            table[p] = contrib
            contrib = ((contrib << np.uint32(8)) & np.uint32(0xFFFFFFFF)) ^ _TABLE[contrib >> 24]
        zeros = 0xFFFFFFFF
        tab = _TABLE.tolist()
        for _ in range(m):
            zeros = ((zeros << 8) & 0xFFFFFFFF) ^ tab[zeros >> 24]
        _POSITION_TABLES[m] = (zeros, table[:m])
    return _POSITION_TABLES[m]


def crc32_mpeg2_rows(rows: U8) -> npt.NDArray[np.uint32]:
    """CRC-32/MPEG-2 of each row of a (n, m) uint8 array, vectorised over rows (one table
    look-up per byte and an XOR across each row: the same values as the byte-serial
    register update, by linearity)."""
    n, m = rows.shape
    zeros, table = _position_tables(m)
    if m == 0:
        return np.full(n, zeros, np.uint32)
    parts = table[np.arange(m), rows]  # (n, m): what each byte adds
    return np.bitwise_xor.reduce(parts, axis=1) ^ np.uint32(zeros)


def encode_frames(
    gyro_rad: npt.NDArray[np.float64],
    accel_g: npt.NDArray[np.float64],
    status: U8,
    sequence: U8,
    temp_c: npt.NDArray[np.int16],
    crc_xor: npt.NDArray[np.uint32] | None = None,
) -> U8:
    """Build n frames.

    Args:
        gyro_rad: (n, 3) delta angles x, y, z (rad), rounded to float32.
        accel_g: (n, 3) accelerations x, y, z (g), rounded to float32.
        status: (n,) status bytes (bits 3 and 7 must be 0).
        sequence: (n,) 0..127.
        temp_c: (n,) temperatures (degC).
        crc_xor: optional (n,) values XORed into the CRC (non-zero = a corrupted CRC).

    Returns:
        (n, 36) uint8 frames.
    """
    n = gyro_rad.shape[0]
    if np.any(status & 0x88) or np.any(sequence > 127):
        raise ValueError("status bits 3/7 must be 0 and sequence 0..127")
    if n <= _SCALAR_MAX:
        return _encode_few(gyro_rad, accel_g, status, sequence, temp_c, crc_xor)
    out = np.empty((n, FRAME_BYTES), dtype=np.uint8)
    out[:, 0:4] = np.frombuffer(HEADER, dtype=np.uint8)
    out[:, 4:16] = gyro_rad.astype(">f4").view(np.uint8).reshape(n, 12)
    out[:, 16:28] = accel_g.astype(">f4").view(np.uint8).reshape(n, 12)
    out[:, 28] = status
    out[:, 29] = sequence
    out[:, 30:32] = temp_c.astype(">i2").view(np.uint8).reshape(n, 2)
    crc = crc32_mpeg2_rows(out[:, :32])
    if crc_xor is not None:
        crc = crc ^ crc_xor.astype(np.uint32)
    out[:, 32:36] = crc.astype(">u4").view(np.uint8).reshape(n, 4)
    return out


def encode_sent_frames(
    gyro_rad: npt.NDArray[np.float64],
    accel_g: npt.NDArray[np.float64],
    sequence: U8,
    temp_c: npt.NDArray[np.int16],
) -> U8:
    """Frames as a healthy gyro sends them: :func:`encode_frames` with every status byte
    ``STATUS_OK`` and every CRC good (``sequence`` must be 0..127), without its checks."""
    n = gyro_rad.shape[0]
    if n > _SCALAR_MAX:
        return encode_frames(gyro_rad, accel_g, np.full(n, STATUS_OK, np.uint8), sequence, temp_c)
    out = bytearray()
    pack, crc, word = _BODY.pack, _CRC, _CRC_WORD.pack
    rows = zip(
        gyro_rad.astype(np.float32).tolist(),
        accel_g.astype(np.float32).tolist(),
        sequence.tolist(),
        temp_c.tolist(),
        strict=True,
    )
    for g, a, seq, temp in rows:
        body = pack(HEADER, *g, *a, STATUS_OK, seq, temp)
        out += body
        out += word(crc(body))
    return np.frombuffer(bytes(out), dtype=np.uint8).reshape(n, FRAME_BYTES)


def _encode_few(
    gyro_rad: npt.NDArray[np.float64],
    accel_g: npt.NDArray[np.float64],
    status: U8,
    sequence: U8,
    temp_c: npt.NDArray[np.int16],
    crc_xor: npt.NDArray[np.uint32] | None,
) -> U8:
    """Same bytes as the vectorised path, frame by frame (for the few frames of a window).

    float64 -> float32 rounds to nearest-even in both struct and numpy.
    """
    out = bytearray()
    g32 = gyro_rad.astype(np.float32).tolist()
    a32 = accel_g.astype(np.float32).tolist()
    xor = [0] * len(g32) if crc_xor is None else crc_xor.tolist()
    for i, (g, a) in enumerate(zip(g32, a32, strict=True)):
        body = _BODY.pack(HEADER, *g, *a, int(status[i]), int(sequence[i]), int(temp_c[i]))
        out += body + struct.pack(">I", _CRC(body) ^ xor[i])
    return np.frombuffer(bytes(out), dtype=np.uint8).reshape(len(g32), FRAME_BYTES)


def decode_frame(frame: bytes) -> dict[str, object]:
    """Decode one frame (for tests and tools); raises ``ValueError`` on a malformed frame."""
    if len(frame) != FRAME_BYTES or frame[:4] != HEADER:
        raise ValueError("not a 36-byte Format A frame")
    gx, gy, gz, ax, ay, az = struct.unpack(">6f", frame[4:28])
    status, seq = frame[28], frame[29]
    (temp,) = struct.unpack(">h", frame[30:32])
    (crc,) = struct.unpack(">I", frame[32:36])
    calc = int(crc32_mpeg2_rows(np.frombuffer(frame[:32], dtype=np.uint8)[None, :])[0])
    return {
        "gyro_rad": (gx, gy, gz),
        "accel_g": (ax, ay, az),
        "status": status,
        "sequence": seq,
        "temp_c": temp,
        "crc": crc,
        "crc_ok": crc == calc,
    }
