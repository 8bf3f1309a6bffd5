"""Exact conversion between seconds and integer MCU clock cycles."""

from __future__ import annotations

import math
from fractions import Fraction
from typing import Literal

Rounding = Literal["exact", "floor", "ceil", "nearest"]


def seconds_to_cycles(
    seconds: float | int | Fraction, clock_hz: int, rounding: Rounding = "exact"
) -> int:
    """Convert a time in seconds to a whole number of clock cycles.

    A float is read as the decimal it prints as (``0.001`` is one millisecond exactly), so the
    conversion is exact whenever the decimal is.

    Args:
        seconds: time in s.
        clock_hz: clock frequency in Hz (positive).
        rounding: ``exact`` raises ``ValueError`` if the time is not a whole number of cycles;
            ``floor``/``ceil``/``nearest`` (ties upward) round as named.

    Returns:
        The time in cycles.
    """
    if clock_hz <= 0:
        raise ValueError(f"clock_hz: expected a positive integer, got {clock_hz!r}")
    if isinstance(seconds, float):
        if not math.isfinite(seconds):
            raise ValueError(f"seconds: expected a finite time, got {seconds!r}")
        exact = Fraction(repr(seconds)) * clock_hz
    else:
        exact = Fraction(seconds) * clock_hz
    if rounding == "exact":
        if exact.denominator != 1:
            raise ValueError(
                f"{seconds!r} s is not a whole number of cycles at {clock_hz} Hz "
                "(name a rounding mode)"
            )
        return int(exact)
    if rounding == "floor":
        return math.floor(exact)
    if rounding == "ceil":
        return math.ceil(exact)
    if rounding == "nearest":
        down = math.floor(exact)
        frac = exact - down
        return down + 1 if frac >= Fraction(1, 2) else down
    raise ValueError(f"rounding: expected exact|floor|ceil|nearest, got {rounding!r}")


def cycles_to_seconds(cycles: int, clock_hz: int) -> float:
    """Cycles -> seconds as a float (for reports and physics, never for scheduling)."""
    return cycles / clock_hz
