"""Integer time: exact conversions, named rounding, the clock tree."""

from __future__ import annotations

from decimal import Decimal
from fractions import Fraction

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model.mcu import ClockTree, cycles_to_seconds, seconds_to_cycles


def test_exact_conversions() -> None:
    assert seconds_to_cycles("0.001", 168_000_000) == 168_000
    assert seconds_to_cycles(0.001, 168_000_000) == 168_000  # read as written
    assert seconds_to_cycles(Decimal("1e-6"), 168_000_000) == 168
    assert seconds_to_cycles(Fraction(1, 921_600) * 10, 184_320_000) == 2000
    assert cycles_to_seconds(168, 168_000_000) == Fraction(1, 1_000_000)


def test_inexact_values_need_a_rounding_mode() -> None:
    third = Fraction(1, 3) / 168_000_000 * 1000  # 333.33 cycles
    with pytest.raises(ValueError, match="rounding"):
        seconds_to_cycles(third, 168_000_000)
    assert seconds_to_cycles(third, 168_000_000, "floor") == 333
    assert seconds_to_cycles(third, 168_000_000, "ceil") == 334
    assert seconds_to_cycles(third, 168_000_000, "nearest") == 333
    assert seconds_to_cycles(Fraction(5, 2) / 168_000_000, 168_000_000, "nearest") == 2
    with pytest.raises(ValueError, match="unknown rounding"):
        seconds_to_cycles(third, 168_000_000, "up")  # type: ignore[arg-type]


@pytest.mark.parametrize("bad", [True, float("nan"), float("inf"), "abc", None])
def test_bad_time_values(bad: object) -> None:
    with pytest.raises(ValueError):
        seconds_to_cycles(bad, 1000)  # type: ignore[arg-type]


@given(st.integers(0, 10**15), st.integers(1, 10**9))
def test_round_trip(cycles: int, hz: int) -> None:
    assert seconds_to_cycles(cycles_to_seconds(cycles, hz), hz) == cycles


def test_clock_tree() -> None:
    clk = ClockTree()
    assert (clk.hclk_hz, clk.apb1_div, clk.apb2_div) == (168_000_000, 4, 2)
    assert clk.timer_div(1) == 2 and clk.timer_div(2) == 1  # 84 MHz and 168 MHz timers
    assert ClockTree(apb1_div=1).timer_div(1) == 1
    assert clk.cycles("1e-3") == 168_000
    with pytest.raises(ValueError):
        ClockTree(apb1_div=3)
    with pytest.raises(ValueError):
        ClockTree(hclk_hz=0)
