"""sin/cos in Q62 against an independent 40-digit reference."""

from __future__ import annotations

import math
import random
from decimal import Decimal, getcontext

import pytest

from firmware_model.firmware import SIN_TABLE_Q62, sin_cos_q62

getcontext().prec = 50
PI = Decimal("3.141592653589793238462643383279502884197169399375105820974944")
ERROR_BOUND = 3e-18  # the documented bound (docs/fixed_point.md)


def _sin_cos_decimal(angle: int) -> tuple[Decimal, Decimal]:
    """sin, cos of angle * 2 pi / 2^64 by Taylor series in 50-digit decimal arithmetic."""
    x = Decimal(angle % 2**64) / Decimal(2**64) * 2 * PI
    if x > PI:
        x -= 2 * PI
    s = term = x
    c = cterm = Decimal(1)
    for n in range(1, 40):
        term = -term * x * x / ((2 * n) * (2 * n + 1))
        cterm = -cterm * x * x / ((2 * n - 1) * (2 * n))
        s += term
        c += cterm
    return s, c


def _error(angle: int) -> float:
    s, c = sin_cos_q62(angle)
    rs, rc = _sin_cos_decimal(angle)
    scale = Decimal(2**62)
    return float(max(abs(Decimal(s) / scale - rs), abs(Decimal(c) / scale - rc)))


def test_table_entries_are_correctly_rounded() -> None:
    for j in (0, 1, 85, 128, 200, 255, 256):
        exact = _sin_cos_decimal(j << 54)[0] * Decimal(2**62)  # j pi/512 = j 2^54 BA64
        assert abs(Decimal(SIN_TABLE_Q62[j]) - exact) <= Decimal("0.5000001")
    assert SIN_TABLE_Q62[0] == 0
    assert SIN_TABLE_Q62[256] == 2**62


def test_random_angles_within_bound() -> None:
    rng = random.Random(5)
    worst = max(_error(rng.getrandbits(64)) for _ in range(1500))
    assert worst < ERROR_BOUND


@pytest.mark.parametrize("quadrant", range(4))
def test_worst_remainders_in_every_quadrant(quadrant: int) -> None:
    """The Taylor step is longest half-way between table points: |b| = 2^53."""
    for j in (0, 1, 127, 255):
        base = (quadrant << 62) + (j << 54)
        for b in (-(1 << 53), (1 << 53) - 1, 0, 12345):
            assert _error(base + b) < ERROR_BOUND


def test_exact_at_the_axes() -> None:
    assert sin_cos_q62(0) == (0, 2**62)
    assert sin_cos_q62(1 << 62) == (2**62, 0)
    assert sin_cos_q62(1 << 63) == (0, -(2**62))
    assert sin_cos_q62(3 << 62) == (-(2**62), 0)
    assert sin_cos_q62(-(1 << 62)) == sin_cos_q62(3 << 62)  # any int, taken mod 2^64


def test_agrees_with_math_sin() -> None:
    rng = random.Random(9)
    for _ in range(20000):
        a = rng.getrandbits(64)
        s, c = sin_cos_q62(a)
        th = (a - (a >> 63 << 64)) * (2 * math.pi / 2**64)  # signed, |th| <= pi
        assert abs(s / 2**62 - math.sin(th)) < 2e-15  # float64 rounding of th itself
        assert abs(c / 2**62 - math.cos(th)) < 2e-15  # float64 rounding of th itself
