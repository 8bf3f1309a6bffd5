"""Every fixed-point format, constant and rounding rule of the firmware, in one place.

Formats (``Q_FORMATS`` lists them for the docs and the test-vector file):

========== ========== ================= ======================================================
name       C type     LSB               holds
========== ========== ================= ======================================================
BA64       uint64_t   2^-64 turn        heading (wraps for free); int64_t for signed deltas
BA32       int32_t    2^-32 turn        heading and gyro sum on the wire
POS_Q24    int64_t    2^-24 um          position accumulators (range +-549.7 km)
STEP_Q32   int64_t    2^-32 um          per-step travel and displacement (range +-2147 m)
Q62        int64_t    2^-62             sin, cos, sec(alpha), tan(alpha), sinc; |v| <= 1.99
RAD_Q62    int64_t    2^-62 rad         small angles in radians (the step's rotation)
Q30        int32_t    2^-30             calibration factors k_x, k_y, gyro_scale (Q2.30)
UM         int32_t    1 um              wire position, configured lengths
URAD       int32_t    1 urad            alpha_rad
NRADPS     int32_t    1e-9 rad/s        gyro_bias_radps
UMPS       int32_t    1 um/s            wire velocity
URADPS     int32_t    1 urad/s          wire angular rate
WHEEL      int64_t+u8 2^-shift um/count travel per count: mantissa in [2^61, 2^62), shift
========== ========== ================= ======================================================

Rounding rules:

- every product, shift and conversion: **round half up** (add half an LSB, shift right
  arithmetically), see :mod:`firmware_model.firmware._intmath`;
- float32 gyro word -> BA64: **round half away from zero** (the magnitude is rounded half up,
  then the sign applied), so equal CCW and CW words cancel exactly;
- to the wire (UM, BA32, UMPS, URADPS): round half up, then positions and rates saturate to
  int32 and headings wrap; the float reference uses ``floor(v + 0.5)`` for the same fields.

Constants are derived at import from an integer pi (Machin's formula, 256 bits) so no float
enters the firmware; in C they are the literals that ``constants()`` returns.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from firmware_model.firmware._intmath import (
    INT32_MAX,
    INT32_MIN,
    MASK32,
    MASK64,
    shr_round,
    wrap_i32,
)


@dataclass(frozen=True)
class QFormat:
    """One named fixed-point format.

    Attributes:
        name: short name used in code comments, docs and the vector file.
        ctype: C type that holds it.
        lsb: value of one LSB, as text (exact).
        unit: SI unit of the value.
        holds: what the firmware keeps in it.
    """

    name: str
    ctype: str
    lsb: str
    unit: str
    holds: str


Q_FORMATS: Final[tuple[QFormat, ...]] = (
    QFormat("BA64", "uint64_t", "2^-64", "turn", "heading; int64_t for signed angle deltas"),
    QFormat("BA32", "int32_t", "2^-32", "turn", "wire heading_rad, wire gyro_sum_rad"),
    QFormat("POS_Q24", "int64_t", "2^-24", "um", "position accumulators, reported point"),
    QFormat("STEP_Q32", "int64_t", "2^-32", "um", "per-step wheel travel and displacement"),
    QFormat("Q62", "int64_t", "2^-62", "1", "sin, cos, sec(alpha), tan(alpha), sinc"),
    QFormat("RAD_Q62", "int64_t", "2^-62", "rad", "rotation of one step in radians"),
    QFormat("Q30", "int32_t", "2^-30", "1", "k_x, k_y, gyro_scale (Q2.30 config parameters)"),
    QFormat("UM", "int32_t", "1e-6", "m", "wire x_m/y_m, configured lengths"),
    QFormat("URAD", "int32_t", "1e-6", "rad", "alpha_rad"),
    QFormat("NRADPS", "int32_t", "1e-9", "rad/s", "gyro_bias_radps, estimated bias"),
    QFormat("UMPS", "int32_t", "1e-6", "m/s", "wire vx_mps/vy_mps"),
    QFormat("URADPS", "int32_t", "1e-6", "rad/s", "wire omega_radps"),
    QFormat("WHEEL", "int64_t + shift", "2^-shift", "um/count", "wheel travel per count"),
)

#: Rounding rules, for the docs and the vector file.
ROUNDING: Final[dict[str, str]] = {
    "products_and_shifts": "round half up: (x + 2^(s-1)) >> s, arithmetic shift",
    "float32_to_BA64": "round half away from zero (magnitude rounded half up, then signed)",
    "to_wire": "round half up; positions and rates saturate to int32, headings wrap",
}


# ---------------------------------------------------------------------------------------------
# An integer pi, and the constants derived from it
# ---------------------------------------------------------------------------------------------


def _atan_inv(x: int, one: int) -> int:
    """atan(1/x) * one by its alternating series, in integers (truncating, guarded by caller)."""
    power = one // x
    total = power
    x2 = x * x
    n = 1
    sign = 1
    while power:
        power //= x2
        n += 2
        sign = -sign
        total += sign * (power // n)
    return total


def pi_scaled(bits: int) -> int:
    """``round(pi * 2^bits)`` by Machin's formula pi = 16 atan(1/5) - 4 atan(1/239)."""
    guard = 32
    one = 1 << (bits + guard)
    pi = 16 * _atan_inv(5, one) - 4 * _atan_inv(239, one)
    return shr_round(pi, guard)


_PREC: Final = 256
_PI_HI: Final = pi_scaled(_PREC)

#: pi * 2^61 (fits int64): BA64 -> RAD_Q62 is ``mul64(ba, PI_Q61, 62)``.
PI_Q61: Final = shr_round(_PI_HI, _PREC - 61)
#: 2^64 / pi (Q1 of 2^63/pi, the BA64 per radian): float32 radians -> BA64.
BA64_PER_RAD_Q1: Final = ((1 << (_PREC + 64 + 1)) // _PI_HI + 1) >> 1
#: 2^63 / (pi * 1e6) * 2^20: URAD -> BA64 is ``mul64(urad, BA64_PER_URAD_Q20, 20)``.
BA64_PER_URAD_Q20: Final = ((1 << (_PREC + 63 + 20 + 1)) // (_PI_HI * 10**6) + 1) >> 1
#: 2^63 / (pi * 1e15) * 2^50: (NRADPS * step_us) -> BA64 per step.
BA64_PER_FRAD_Q50: Final = ((1 << (_PREC + 63 + 50 + 1)) // (_PI_HI * 10**15) + 1) >> 1

ONE_Q62: Final = 1 << 62
HALF_Q62: Final = 1 << 61


def _inv_q62(n: int) -> int:
    return ((1 << 63) // n + 1) >> 1


#: Taylor coefficients 1/n! in Q62 used by the trig and sinc polynomials.
INV6_Q62: Final = _inv_q62(6)
INV24_Q62: Final = _inv_q62(24)
INV120_Q62: Final = _inv_q62(120)
INV5040_Q62: Final = _inv_q62(5040)
INV362880_Q62: Final = _inv_q62(362880)


def constants() -> dict[str, int]:
    """Every integer constant of the firmware by name (the literals of the C port)."""
    return {
        "PI_Q61": PI_Q61,
        "BA64_PER_RAD_Q1": BA64_PER_RAD_Q1,
        "BA64_PER_URAD_Q20": BA64_PER_URAD_Q20,
        "BA64_PER_FRAD_Q50": BA64_PER_FRAD_Q50,
        "ONE_Q62": ONE_Q62,
        "HALF_Q62": HALF_Q62,
        "INV6_Q62": INV6_Q62,
        "INV24_Q62": INV24_Q62,
        "INV120_Q62": INV120_Q62,
        "INV5040_Q62": INV5040_Q62,
        "INV362880_Q62": INV362880_Q62,
    }


# ---------------------------------------------------------------------------------------------
# Conversions
# ---------------------------------------------------------------------------------------------

#: A gyro delta angle per frame at or above 1/8 turn (pi/4 rad) is refused as out of range.
MAX_FRAME_BA64: Final = 1 << 61


def f32_to_ba64(word: int) -> int | None:
    """A float32 bit pattern (radians) as a signed BA64 angle, integer operations only.

    value = (-1)^s * m * 2^e with m the 24-bit significand (implicit 1 for normals, none for
    subnormals); BA64 = value * 2^64 / (2 pi) = m * BA64_PER_RAD_Q1 * 2^(e - 1), a 24x63-bit
    (96-bit) product shifted right by 1 - e and rounded half away from zero.

    Args:
        word: uint32 bit pattern of an IEEE 754 binary32.

    Returns:
        The angle in BA64 units (signed), or ``None`` for NaN, +-Inf and any magnitude of
        1/8 turn or more (a delta angle no gyro of this class can produce in one frame).
    """
    exp = (word >> 23) & 0xFF
    frac = word & 0x7FFFFF
    if exp == 0xFF:
        return None  # Inf or NaN
    if exp == 0:
        if frac == 0:
            return 0  # +-0
        mant, e = frac, -149  # subnormal: no implicit bit
    else:
        mant, e = frac | 0x800000, exp - 150
    shift = 1 - e
    if shift <= 0:
        return None  # |value| >= 2^23 rad
    if shift > 90:
        return 0  # m * K < 2^87 <= 2^(shift - 1): rounds to zero
    mag = (mant * BA64_PER_RAD_Q1 + (1 << (shift - 1))) >> shift
    if mag >= MAX_FRAME_BA64:
        return None
    return -mag if word & 0x80000000 else mag


def ba64_to_ba32(heading: int) -> int:
    """BA64 heading (any int, taken mod 2^64) -> wire BA32 (int32), rounded half up."""
    return wrap_i32(((heading & MASK64) + (1 << 31)) >> 32)


def ba32_to_ba64(heading: int) -> int:
    """Wire BA32 (int32) -> BA64 heading (uint64), exact."""
    return (heading & MASK32) << 32


def q24_to_um(pos: int) -> int:
    """POS_Q24 -> wire micrometres (int32): rounded half up, saturated."""
    um = shr_round(pos, 24)
    if um > INT32_MAX:
        return INT32_MAX
    if um < INT32_MIN:
        return INT32_MIN
    return um


def um_to_q24(um: int) -> int:
    """Micrometres (int32) -> POS_Q24, exact."""
    return um << 24
