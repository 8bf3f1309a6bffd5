"""Declared handler costs: named paths, each with its reason."""

from __future__ import annotations

import pytest

from firmware_model.mcu import Cost, CostTable


def test_paths_are_ints_with_reasons() -> None:
    t = CostTable("isr", fast=(40, "ten loads"), slow=(95, "crc over 4 bytes"))
    assert t.fast == 40 and isinstance(t.fast, int) and t.fast.reason == "ten loads"
    assert t.fast + t.slow == 135
    assert (t.max, t.min) == (95, 40)
    assert list(t.paths) == ["fast", "slow"]
    assert "| slow | 95 | crc over 4 bytes |" in t.describe()


def test_bad_declarations_are_refused() -> None:
    with pytest.raises(ValueError, match="reason"):
        CostTable("isr", a=(10, " "))
    with pytest.raises(ValueError, match="at least 1"):
        CostTable("isr", a=(0, "nothing"))
    with pytest.raises(TypeError):
        Cost(1.5, "half")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="reserved"):
        CostTable("isr", max=(3, "x"))
    with pytest.raises(ValueError):
        CostTable("isr")
    with pytest.raises(AttributeError, match="no path"):
        _ = CostTable("isr", a=(3, "x")).b
