"""The written-out step and sin/cos equal their helper forms (the C port's) bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.firmware import (
    CORE_PARAMS,
    FixedOdometry,
    FixedPointOverflowError,
    OdometryConfig,
)
from firmware_model.firmware._trig import (
    _table_point,
    _table_point_reference,
    sin_cos_q62,
    sin_cos_q62_reference,
)
from protocol.catalogue import PARAMS_BY_NAME


def _config(rng: np.random.Generator) -> OdometryConfig:
    values = {}
    for name in CORE_PARAMS:  # the parameters the step reads, over their whole ranges
        p = PARAMS_BY_NAME[name]
        if p.choices:
            values[name] = int(rng.choice(list(p.choices)))
        elif rng.random() < 0.2:
            values[name] = int(rng.choice([p.lo, p.hi]))
        else:
            values[name] = int(rng.integers(p.lo, p.hi, endpoint=True))
    if rng.random() < 0.7:
        values["bias_time_ms"] = 0
    return OdometryConfig.from_raw(values)


def _state(core: FixedOdometry) -> tuple[object, ...]:
    return (
        core.internal(),
        core.pose_raw(),
        core.velocity_raw(),
        core.raw_totals(),
        core.flags(),
        tuple(core.count_jumps),
        core.bias(),
        core.steps,
    )


def _drive(seed: int) -> int:
    """Run a fast and a reference core side by side on random inputs; return steps done."""
    rng = np.random.Generator(np.random.PCG64(seed))
    cfg = _config(rng)
    fast, ref = FixedOdometry(cfg), FixedOdometry(cfg)
    cx = cy = 0
    for k in range(300):
        r = rng.random()
        if r < 0.02:
            cx += int(rng.integers(40_000, 1 << 31))  # a count jump (refused), or a wrap
        else:
            cx += int(rng.integers(-3000, 3001))
            cy += int(rng.integers(-3000, 3001))
        for _ in range(int(rng.integers(0, 3))):
            delta = int(rng.integers(-(1 << 58), 1 << 58))
            fast.add_gyro_delta(delta)
            ref.add_gyro_delta(delta)
        if rng.random() < 0.03:
            pose = [int(v) for v in rng.integers(-(1 << 31), 1 << 31, 3)]
            fast.set_pose(*pose)
            ref.set_pose(*pose)
        outcome: list[int | str] = []
        for step in (fast.step, ref.step_reference):
            try:
                outcome.append(step(cx, cy))
            except FixedPointOverflowError as err:
                outcome.append(f"{type(err).__name__}: {err}")
        assert outcome[0] == outcome[1], f"step {k}"
        assert _state(fast) == _state(ref), f"step {k}"
        if isinstance(outcome[0], str):
            return k
    return 300


@pytest.mark.parametrize("seed", range(40))
def test_step_equals_the_reference_form(seed: int) -> None:
    assert _drive(seed) > 0


def test_an_overflow_raises_the_same_error_in_both_forms() -> None:
    cfg = OdometryConfig.from_raw({"bias_time_ms": 0, "pose_point": 0})
    fast, ref = FixedOdometry(cfg), FixedOdometry(cfg)
    for core in (fast, ref):
        core._xr = (1 << 63) - 10  # the odometer origin at the edge of int64
    with pytest.raises(FixedPointOverflowError) as a:
        fast.step(30_000, 0)
    with pytest.raises(FixedPointOverflowError) as b:
        ref.step_reference(30_000, 0)
    assert str(a.value) == str(b.value)


@settings(max_examples=3000, deadline=None)
@given(st.integers(-(1 << 70), 1 << 70))
def test_sin_cos_equals_the_reference_form(angle: int) -> None:
    assert sin_cos_q62(angle) == sin_cos_q62_reference(angle)


def test_sin_cos_at_every_table_point_and_half_way() -> None:
    for i in range(1024):
        for a in ((i << 54) - 1, i << 54, (i << 54) + (1 << 53), (i << 54) + (1 << 53) - 1):
            assert sin_cos_q62(a) == sin_cos_q62_reference(a)
            for turns in (-2, -1, 0, 1):  # any int angle, taken modulo 2^64
                assert _table_point(a + (turns << 64)) == _table_point_reference(a)


@settings(max_examples=3000, deadline=None)
@given(st.integers(-(1 << 70), 1 << 70))
def test_table_point_equals_the_reference_form(angle: int) -> None:
    b, _, _ = _table_point(angle)
    assert -(1 << 53) <= b < 1 << 53
    assert _table_point(angle) == _table_point_reference(angle)
