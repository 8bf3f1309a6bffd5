"""Integer time: the clock tree and exact conversion between seconds and CPU cycles.

Simulated time is an integer count of CPU (HCLK) cycles. Peripheral clocks are integer
divisions of HCLK, so every peripheral period is an integer number of CPU cycles.
"""

from __future__ import annotations

from dataclasses import dataclass
from decimal import Decimal
from fractions import Fraction
from typing import Literal

#: How to round a time that is not a whole number of cycles.
Rounding = Literal["floor", "ceil", "nearest"]

TimeValue = int | float | str | Fraction | Decimal


def _as_fraction(value: TimeValue) -> Fraction:
    """Exact rational value of ``value``; a float is read as the decimal its repr shows."""
    if isinstance(value, bool):
        raise ValueError(f"expected a time in seconds, got {value!r}")
    if isinstance(value, float):
        # 0.001 means 1/1000 as written, not the binary double closest to it.
        if value != value or value in (float("inf"), float("-inf")):
            raise ValueError(f"expected a finite time, got {value!r}")
        return Fraction(repr(value))
    try:
        return Fraction(value)
    except (ValueError, TypeError, ZeroDivisionError) as err:
        raise ValueError(f"expected a time in seconds, got {value!r}") from err


def round_fraction(value: Fraction, rounding: Rounding | None, what: str) -> int:
    """``value`` as an integer; raises ``ValueError`` if inexact and ``rounding`` is None.

    ``nearest`` rounds half to even.
    """
    if value.denominator == 1:
        return value.numerator
    if rounding is None:
        raise ValueError(f"{what} = {value} is not a whole number; name a rounding mode")
    if rounding == "floor":
        return value.numerator // value.denominator
    if rounding == "ceil":
        return -((-value.numerator) // value.denominator)
    if rounding == "nearest":
        return round(value)
    raise ValueError(f"unknown rounding mode {rounding!r}: expected floor, ceil or nearest")


def seconds_to_cycles(seconds: TimeValue, hz: int, rounding: Rounding | None = None) -> int:
    """Convert a duration in seconds to clock cycles at ``hz``.

    Raises:
        ValueError: the result is not a whole number of cycles and no ``rounding`` is named,
            or the input is not a number.
    """
    return round_fraction(_as_fraction(seconds) * hz, rounding, f"{seconds} s at {hz} Hz")


def cycles_to_seconds(cycles: int, hz: int) -> Fraction:
    """The exact duration of ``cycles`` clock cycles at ``hz``, in seconds."""
    return Fraction(cycles, hz)


@dataclass(frozen=True)
class ClockTree:
    """STM32F4-style clock tree: HCLK and the two APB prescalers.

    Attributes:
        hclk_hz: CPU and AHB clock in Hz (the unit of simulated time).
        apb1_div: HCLK cycles per APB1 (PCLK1) cycle: 1, 2, 4, 8 or 16.
        apb2_div: HCLK cycles per APB2 (PCLK2) cycle: 1, 2, 4, 8 or 16.
    """

    hclk_hz: int = 168_000_000
    apb1_div: int = 4
    apb2_div: int = 2

    def __post_init__(self) -> None:
        if not isinstance(self.hclk_hz, int) or self.hclk_hz <= 0:
            raise ValueError(f"hclk_hz: expected a positive integer, got {self.hclk_hz!r}")
        for name in ("apb1_div", "apb2_div"):
            div = getattr(self, name)
            if div not in (1, 2, 4, 8, 16):
                raise ValueError(f"{name}: expected 1, 2, 4, 8 or 16, got {div!r}")

    def cycles(self, seconds: TimeValue, rounding: Rounding | None = None) -> int:
        """``seconds`` in CPU cycles (raises on an inexact value unless ``rounding`` is named)."""
        return seconds_to_cycles(seconds, self.hclk_hz, rounding)

    def seconds(self, cycles: int) -> Fraction:
        """``cycles`` CPU cycles in seconds, exactly."""
        return cycles_to_seconds(cycles, self.hclk_hz)

    def apb_div(self, bus: int) -> int:
        """HCLK cycles per peripheral-clock cycle of APB ``bus`` (1 or 2)."""
        return self.apb1_div if bus == 1 else self.apb2_div

    def timer_div(self, bus: int) -> int:
        """HCLK cycles per timer-clock cycle on APB ``bus``.

        As on STM32F4 (RM0090, clock tree): the timer clock is PCLK x2 when the APB prescaler
        is not 1, else PCLK.
        """
        div = self.apb_div(bus)
        return div if div == 1 else div // 2
