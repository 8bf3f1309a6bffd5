"""Q formats, constants, rounding helpers and the float32 -> BA64 conversion."""

from __future__ import annotations

import math
import struct
from fractions import Fraction

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model.firmware import FixedPointOverflowError, ba32_to_ba64, ba64_to_ba32
from firmware_model.firmware import _intmath as im
from firmware_model.firmware import _qformat as qf

# pi to 60 decimal places (a published constant, e.g. OEIS A000796).
PI_DIGITS = Fraction("3.141592653589793238462643383279502884197169399375105820974944")


def _round_half_up(x: Fraction) -> int:
    return math.floor(x + Fraction(1, 2))


def test_pi_matches_published_digits() -> None:
    got = Fraction(qf.pi_scaled(190), 2**190)
    assert abs(got - PI_DIGITS) < Fraction(1, 10**56)
    assert _round_half_up(PI_DIGITS * 2**61) == qf.PI_Q61


@pytest.mark.parametrize(
    ("name", "exact"),
    [
        ("BA64_PER_RAD_Q1", Fraction(2**64) / PI_DIGITS),
        ("BA64_PER_URAD_Q20", Fraction(2**83) / (PI_DIGITS * 10**6)),
        ("BA64_PER_FRAD_Q50", Fraction(2**113) / (PI_DIGITS * 10**15)),
        ("INV6_Q62", Fraction(2**62, 6)),
        ("INV362880_Q62", Fraction(2**62, 362880)),
    ],
)
def test_constants_are_rounded_exact_values(name: str, exact: Fraction) -> None:
    value = qf.constants()[name]
    assert value == _round_half_up(exact)
    assert 0 < value < 2**63  # every constant fits int64_t


@given(st.integers(-(2**70), 2**70), st.integers(1, 60))
def test_shr_round_is_round_half_up(x: int, s: int) -> None:
    assert im.shr_round(x, s) == _round_half_up(Fraction(x, 2**s))


@given(st.integers(im.INT64_MIN, im.INT64_MAX), st.integers(im.INT64_MIN, im.INT64_MAX))
def test_mul64_rounds_the_full_product_or_refuses(a: int, b: int) -> None:
    exact = _round_half_up(Fraction(a * b, 2**62))
    if im.INT64_MIN <= exact <= im.INT64_MAX:
        assert im.mul64(a, b, 62) == exact
    else:
        with pytest.raises(FixedPointOverflowError):
            im.mul64(a, b, 62)


def test_mul32x64_refuses_a_wide_first_operand() -> None:
    with pytest.raises(FixedPointOverflowError):
        im.mul32x64(2**31, 1, 1)
    assert im.mul32x64(-(2**31), 3, 1) == _round_half_up(Fraction(-(2**31) * 3, 2))


@given(st.integers(-(2**40), 2**40))
def test_wraps_match_c_casts(x: int) -> None:
    assert im.wrap_i32(x) == struct.unpack("<i", struct.pack("<I", x % 2**32))[0]
    assert im.wrap_i16(x) == struct.unpack("<h", struct.pack("<H", x % 2**16))[0]


@given(st.integers(0, 2**64 - 1))
def test_ba64_to_ba32_rounds_half_up_and_wraps(h: int) -> None:
    expect = _round_half_up(Fraction(h, 2**32)) % 2**32
    assert ba64_to_ba32(h) % 2**32 == expect
    assert -(2**31) <= ba64_to_ba32(h) < 2**31
    assert ba64_to_ba32(ba32_to_ba64(ba64_to_ba32(h))) == ba64_to_ba32(h)


def test_q24_to_um_saturates() -> None:
    assert qf.q24_to_um((2**31) << 24) == im.INT32_MAX
    assert qf.q24_to_um(-(2**40) << 24) == im.INT32_MIN
    assert qf.q24_to_um((5 << 24) + (1 << 23)) == 6  # half rounds up
    assert qf.q24_to_um((-5 << 24) - (1 << 23)) == -5  # ... towards +infinity


# ---- float32 bit pattern -> BA64 --------------------------------------------------------------


def _expected_ba64(word: int) -> int | None:
    """Independent: Python's own float32 decoding, exact rationals, round half away from 0."""
    value = struct.unpack(">f", word.to_bytes(4, "big"))[0]
    if not math.isfinite(value):
        return None
    mag = _round_half_up(abs(Fraction(value)) * qf.BA64_PER_RAD_Q1 / 2)
    if mag >= 2**61:
        return None
    return -mag if math.copysign(1.0, value) < 0 else mag


SPECIAL_WORDS = [
    0x00000000,  # +0
    0x80000000,  # -0
    0x00000001,  # smallest subnormal
    0x807FFFFF,  # largest negative subnormal
    0x00800000,  # smallest normal
    0x1F800000,  # 2^-64 rad: a few BA64 LSB
    0x1F000000,  # 2^-65 rad
    0x3A83126F,  # 1e-3 rad
    0x3F490FDA,  # just below pi/4: accepted
    0x3F490FDB,  # just above pi/4: refused
    0x3F800000,  # 1 rad: refused
    0x7F7FFFFF,  # largest finite: refused
    0x7F800000,  # +Inf
    0xFF800000,  # -Inf
    0x7FC00000,  # quiet NaN
    0x7F800001,  # signalling NaN
]


@pytest.mark.parametrize("word", SPECIAL_WORDS)
def test_f32_special_values(word: int) -> None:
    assert qf.f32_to_ba64(word) == _expected_ba64(word)


def test_f32_edges_behave_as_documented() -> None:
    assert qf.f32_to_ba64(0x00000000) == 0
    assert qf.f32_to_ba64(0x80000000) == 0
    assert qf.f32_to_ba64(0x00000001) == 0  # 1.4e-45 rad is far below one BA64 LSB
    assert qf.f32_to_ba64(0x7FC00000) is None
    assert qf.f32_to_ba64(0x3F490FDB) is None
    assert qf.f32_to_ba64(0x3F490FDA) is not None


@given(st.integers(0, 2**32 - 1))
def test_f32_any_word_matches_exact_conversion(word: int) -> None:
    assert qf.f32_to_ba64(word) == _expected_ba64(word)


@given(st.floats(-0.75, 0.75, width=32))
def test_f32_plausible_deltas_match_float_math(value: float) -> None:
    word = int.from_bytes(struct.pack(">f", value), "big")
    got = qf.f32_to_ba64(word)
    assert got is not None
    assert abs(got - value * 2**63 / math.pi) <= 1 + abs(value) * 2**63 / math.pi * 1e-15
    # symmetric rounding: the negated word gives exactly the negated angle
    assert qf.f32_to_ba64(word ^ 0x80000000) == -got
