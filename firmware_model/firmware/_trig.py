"""sin/cos of a BA64 heading in Q62: a 257-entry quarter-wave table plus a short Taylor step.

Method: the heading ``a`` (2^64 per turn) is split into the nearest of 1024 table points,
``i = round(a / 2^54)``, and a signed remainder ``b`` with ``|b| <= 2^53`` (|x| <= pi/1024 rad).
The table holds sin(j pi / 512) for j = 0..256 in Q62; the quadrant of ``i`` picks sin/cos of
the table point with the right signs. Then

    sin(a) = S cos(x) + C sin(x),  cos(a) = C cos(x) - S sin(x)

with sin(x) = x - x^3/6 + x^5/120 and cos(x) = 1 - x^2/2 + x^4/24 in Q62.

Error bound (docs/fixed_point.md): truncation <= x^6/720 = 1.2e-18 and x^7/5040 < 1e-21 for
|x| <= pi/1024, table rounding 1.1e-19, 10 roundings of 1.1e-19: |error| < 3e-18 for both;
tests check it against a 40-digit decimal reference at random and special angles.

Cost: 7 ``mul64`` + 2 ``mac64`` + table/quadrant bookkeeping (see ``_costs.SIN_COS``).
"""

from __future__ import annotations

from typing import Final

from firmware_model.firmware._intmath import MASK64, mac64, mul64, shr_round
from firmware_model.firmware._qformat import (
    _PI_HI,
    _PREC,
    HALF_Q62,
    INV6_Q62,
    INV24_Q62,
    INV120_Q62,
    ONE_Q62,
    PI_Q61,
)

TABLE_BITS: Final = 10  #: 2^10 table points per turn
QUARTER: Final = 256  #: table points per quarter turn


def _sin_big(num: int, den: int, prec: int) -> int:
    """sin(pi * num / den) * 2^prec by its Taylor series in integers (table generation)."""
    guard = 40
    scale = 1 << (prec + guard)
    x = (_PI_HI * num << (prec + guard)) // (den << _PREC)
    x2 = x * x // scale
    term = x
    total = x
    n = 1
    while term:
        term = -term * x2 // scale // ((n + 1) * (n + 2))
        n += 2
        total += term
    return shr_round(total, guard)


#: sin(j * pi / 512) in Q62, j = 0..256 (a const int64_t[257] in C, 2056 bytes).
SIN_TABLE_Q62: Final[tuple[int, ...]] = tuple(_sin_big(j, 512, 62) for j in range(QUARTER + 1))


def _table_point(angle: int) -> tuple[int, int, int]:
    """The nearest of the 1024 table angles to a BA64 angle, and the rest.

    ``c = angle + 2^53`` splits into the table index ``i = (c >> 54) mod 1024`` and the rest
    ``b = (c mod 2^54) - 2^53``: the signed ``angle - i * 2^54`` reduced modulo 2^64 (the
    reference form, ``((a - (i << 54) + 2^63) & MASK64) - 2^63`` with ``a = angle & MASK64``,
    gives the same value; the tests compare them), for any int ``angle``.

    Returns:
        ``(b, s0, c0)``: the signed rest in BA64 (``-2^53 <= b < 2^53``), and sin and cos of
        table angle ``i`` (``i * pi / 512``) in Q62.
    """
    c = angle + (1 << 53)
    i = (c >> 54) & 1023
    b = (c & ((1 << 54) - 1)) - (1 << 53)
    j = i & 255
    table = SIN_TABLE_Q62
    quadrant = i >> 8
    if quadrant == 0:
        return b, table[j], table[QUARTER - j]
    if quadrant == 1:
        return b, table[QUARTER - j], -table[j]
    if quadrant == 2:
        return b, -table[j], -table[QUARTER - j]
    return b, -table[QUARTER - j], table[j]


def _table_point_reference(angle: int) -> tuple[int, int, int]:
    """:func:`_table_point` as the C port computes the index and rest (uint64 arithmetic)."""
    a = angle & MASK64
    i = ((a + (1 << 53)) >> 54) & 1023
    b = ((a - (i << 54) + (1 << 63)) & MASK64) - (1 << 63)
    _, s0, c0 = _table_point(angle)
    return b, s0, c0


def sin_cos_q62(angle: int) -> tuple[int, int]:
    """(sin, cos) of a BA64 angle in Q62 (value * 2^62); any int, taken modulo 2^64.

    The products are the ``mul64``/``mac64`` of :func:`sin_cos_q62_reference` written out
    (same roundings, bit for bit; tests compare the two), each round half up as
    ``((p >> 61) + 1) >> 1`` (the value of ``(p + 2^61) >> 62``: ``_intmath.shr_round``).
    None can leave int64: ``|b| <= 2^53`` gives ``|x| < 2^54``, ``x^2 < 2^46``, and the
    final sums are below ``2^63``.

    Returns:
        ``(sin, cos)``, each within 3e-18 of the exact value (|result| <= 2^62 + 16).
    """
    b, s0, c0 = _table_point(angle)
    x = ((b * PI_Q61 >> 61) + 1) >> 1  # radians, Q62
    x2 = ((x * x >> 61) + 1) >> 1
    t = ((x2 * INV120_Q62 >> 61) + 1) >> 1
    t = ((x2 * (INV6_Q62 - t) >> 61) + 1) >> 1
    sx = x - (((x * t >> 61) + 1) >> 1)  # x - x^3/6 + x^5/120
    t = ((x2 * INV24_Q62 >> 61) + 1) >> 1
    cx = ONE_Q62 - (((x2 * (HALF_Q62 - t) >> 61) + 1) >> 1)  # 1 - x^2/2 + x^4/24
    return (((s0 * cx + c0 * sx) >> 61) + 1) >> 1, (((c0 * cx - s0 * sx) >> 61) + 1) >> 1


def sin_cos_q62_reference(angle: int) -> tuple[int, int]:
    """:func:`sin_cos_q62` with the integer helpers (the form the C port follows)."""
    b, s0, c0 = _table_point_reference(angle)
    x = mul64(b, PI_Q61, 62)  # radians, Q62
    x2 = mul64(x, x, 62)
    sx = x - mul64(x, mul64(x2, INV6_Q62 - mul64(x2, INV120_Q62, 62), 62), 62)
    cx = ONE_Q62 - mul64(x2, HALF_Q62 - mul64(x2, INV24_Q62, 62), 62)
    return mac64(s0, cx, c0, sx, 62), mac64(c0, cx, -s0, sx, 62)
