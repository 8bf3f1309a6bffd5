"""C integer semantics for the firmware core: fixed-width wrap, range checks, rounded products.

Python ints stand for C ``int32_t``/``int64_t``/``uint32_t``/``uint64_t``. Every value that a C
variable would hold is kept inside its type's range: wrapping types (binary angles, free-running
counters) are reduced explicitly with the ``wrap_*`` functions, and every product helper checks
that its result fits ``int64_t`` (raising :class:`FixedPointOverflowError`, where silicon would
wrap silently).

Rounding rule of every helper here: **round half up** (towards +infinity), i.e. add half an LSB
and shift right arithmetically -- ``(x + (1 << (s - 1))) >> s`` in C on two's complement, where
``>>`` of a negative value is arithmetic (GCC and armcc define it so).

128-bit intermediates: ``mul64``/``mac64`` form the full 128-bit product of two ``int64_t``
before rounding and shifting. C on a 32-bit Cortex-M has no ``__int128``; the C port implements
them with four ``UMULL``/``UMLAL`` partial products per 64x64 product (see docs/fixed_point.md,
"64x64->128 products"). ``mul32x64``/``mac32x64`` need only 96 bits (two partial products).
"""

from __future__ import annotations

from typing import Final

from firmware_model.firmware._errors import FixedPointOverflowError

INT16_MIN: Final = -(1 << 15)
INT16_MAX: Final = (1 << 15) - 1
INT32_MIN: Final = -(1 << 31)
INT32_MAX: Final = (1 << 31) - 1
INT64_MIN: Final = -(1 << 63)
INT64_MAX: Final = (1 << 63) - 1
MASK16: Final = (1 << 16) - 1
MASK32: Final = (1 << 32) - 1
MASK64: Final = (1 << 64) - 1


def wrap_i16(x: int) -> int:
    """``(int16_t)x``: reduce modulo 2^16 into -32768..32767."""
    return ((x + (1 << 15)) & MASK16) - (1 << 15)


def wrap_i32(x: int) -> int:
    """``(int32_t)x``: reduce modulo 2^32 into -2^31..2^31-1."""
    return ((x + (1 << 31)) & MASK32) - (1 << 31)


def wrap_i64(x: int) -> int:
    """``(int64_t)x``: reduce modulo 2^64 into -2^63..2^63-1 (also uint64 -> int64 bits)."""
    return ((x + (1 << 63)) & MASK64) - (1 << 63)


def check_i64(x: int, what: str = "value") -> int:
    """Return ``x`` if it fits ``int64_t``; raise :class:`FixedPointOverflowError` otherwise."""
    if not INT64_MIN <= x <= INT64_MAX:
        raise FixedPointOverflowError(f"{what}: {x} does not fit int64")
    return x


def sat_i32(x: int) -> int:
    """``x`` clamped to -2^31..2^31-1 (``SSAT``-style saturation of a wider value)."""
    if x > INT32_MAX:
        return INT32_MAX
    if x < INT32_MIN:
        return INT32_MIN
    return x


def shr_round(x: int, s: int) -> int:
    """``x / 2^s`` rounded half up (``s >= 1``): ``(x + 2^(s-1)) >> s``.

    The same value as ``((x >> (s - 1)) + 1) >> 1`` for every integer ``x``: with ``x = q
    2^(s-1) + r``, ``0 <= r < 2^(s-1)``, both are ``floor((q + 1) / 2)`` (``r / 2^s < 1/2``
    never carries). The written-out fast paths (``FixedOdometry.step``, ``sin_cos_q62``) use
    that form, whose + 1 acts on the shifted value rather than on a 128-bit product.
    """
    return (x + (1 << (s - 1))) >> s


def mul64(a: int, b: int, s: int) -> int:
    """``round_half_up(a * b / 2^s)`` for int64 ``a``, ``b``: 128-bit product, int64 result.

    Raises:
        FixedPointOverflowError: the result does not fit int64.
    """
    r = (a * b + (1 << (s - 1))) >> s
    if not INT64_MIN <= r <= INT64_MAX:
        raise FixedPointOverflowError(f"mul64({a}, {b}, {s}) = {r} does not fit int64")
    return r


def mac64(a: int, b: int, c: int, d: int, s: int) -> int:
    """``round_half_up((a*b + c*d) / 2^s)``: two 128-bit products, one rounding, int64 result."""
    r = (a * b + c * d + (1 << (s - 1))) >> s
    if not INT64_MIN <= r <= INT64_MAX:
        raise FixedPointOverflowError(f"mac64(..., {s}) = {r} does not fit int64")
    return r


def mul32x64(a: int, b: int, s: int) -> int:
    """``round_half_up(a * b / 2^s)`` for int32 ``a`` and int64 ``b`` (96-bit product)."""
    if not INT32_MIN <= a <= INT32_MAX:
        raise FixedPointOverflowError(f"mul32x64: {a} does not fit int32")
    r = (a * b + (1 << (s - 1))) >> s
    if not INT64_MIN <= r <= INT64_MAX:
        raise FixedPointOverflowError(f"mul32x64({a}, {b}, {s}) = {r} does not fit int64")
    return r


def mac32x64(a: int, b: int, c: int, d: int, s: int) -> int:
    """``round_half_up((a*b + c*d) / 2^s)`` for int32 ``a``, ``c`` and int64 ``b``, ``d``."""
    if not (INT32_MIN <= a <= INT32_MAX and INT32_MIN <= c <= INT32_MAX):
        raise FixedPointOverflowError(f"mac32x64: {a} or {c} does not fit int32")
    r = (a * b + c * d + (1 << (s - 1))) >> s
    if not INT64_MIN <= r <= INT64_MAX:
        raise FixedPointOverflowError(f"mac32x64(..., {s}) = {r} does not fit int64")
    return r


def udiv_round(n: int, d: int) -> int:
    """``round_half_up(n / d)`` for ``0 <= n < 2^63``, ``0 < d < 2^32`` (uint64 division).

    C: ``(n + d / 2) / d`` in ``uint64_t`` (``__aeabi_uldivmod``); used only when the
    configuration changes, never in an interrupt handler.
    """
    if not (0 <= n <= INT64_MAX and 0 < d <= MASK32):
        raise FixedPointOverflowError(f"udiv_round({n}, {d}) outside uint64/uint32")
    return (n + (d >> 1)) // d


def sdiv_round(n: int, d: int) -> int:
    """``round_half_up(n / d)`` for int64 ``n`` and ``0 < d < 2^31`` (floor of ``(2n + d) / 2d``).

    C: ``int64_t`` division on the non-negative offset value; configuration/bias time only.
    """
    if not (INT64_MIN // 4 <= n <= INT64_MAX // 4 and 0 < d <= INT32_MAX):
        raise FixedPointOverflowError(f"sdiv_round({n}, {d}) outside the supported range")
    return (2 * n + d) // (2 * d)
