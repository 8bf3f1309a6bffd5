"""Cycle costs: measured from the C core (cycles_m4.json), and the step's operation counts match
what the code does."""

from __future__ import annotations

import struct
import sys
from collections import Counter
from collections.abc import Callable
from types import FrameType
from typing import Any

import pytest

from firmware_model.firmware import (
    FixedOdometry,
    OdometryConfig,
    _intmath,
    _odometry,
    _trig,
    sin_cos_q62,
)
from firmware_model.firmware import _costs as costs


def _primitives() -> dict[Any, str]:
    """The arithmetic primitives' code objects (of the Python source: the tests that count
    their calls are marked ``pure_python``)."""
    return {
        _intmath.mul64.__code__: "mul64",
        _intmath.mac64.__code__: "mac64",
        _intmath.mul32x64.__code__: "mul32x64",
        _intmath.mac32x64.__code__: "mac32x64",
        _trig.sin_cos_q62.__code__: "sin_cos",
        _trig.sin_cos_q62_reference.__code__: "sin_cos",
    }


def _count_direct_calls(caller: Callable[..., Any], fn: Callable[[], object]) -> Counter[str]:
    """Calls of the arithmetic primitives made directly by ``caller``'s code while ``fn`` runs."""
    counts: Counter[str] = Counter()
    caller_code = caller.__code__
    primitives = _primitives()

    def profile(frame: FrameType, event: str, _arg: object) -> None:
        back = frame.f_back
        if event == "call" and frame.f_code in primitives and back and back.f_code is caller_code:
            counts[primitives[frame.f_code]] += 1

    sys.setprofile(profile)
    try:
        fn()
    finally:
        sys.setprofile(None)
    return counts


@pytest.mark.pure_python
@pytest.mark.parametrize("method", [0, 1, 2])
@pytest.mark.parametrize("point", [0, 1])
def test_step_operation_counts_match_the_declaration(method: int, point: int) -> None:
    cfg = OdometryConfig.from_raw({"integration": method, "pose_point": point, "bias_time_ms": 0})
    core = FixedOdometry(cfg)
    core.step(10, 20)
    core.add_gyro_word(int.from_bytes(struct.pack(">f", 1e-3), "big"))
    # The operations are counted in the helper form the C port follows; ``step`` (the same
    # operations written out) equals it bit for bit (test_fw_odometry_fast.py).
    counts = _count_direct_calls(
        _odometry.FixedOdometry.step_reference, lambda: core.step_reference(30, -5)
    )
    ops = costs.step_ops(method, bool(point))
    assert counts == Counter({k: v for k, v in vars(ops).items() if v}), (
        f"method {method}, point {point}"
    )
    assert core.step(40, -5) == costs.step_cost(method, bool(point)).cycles
    measured = costs.TABLE["handlers"][
        f"step_{costs._METHODS[method]}_{('odometer', 'centre')[point]}"
    ]
    assert (
        measured["min_cycles"] <= costs.step_cost(method, bool(point)).cycles <= measured["cycles"]
    )


@pytest.mark.pure_python
def test_sin_cos_operation_counts() -> None:
    counts = _count_direct_calls(
        _trig.sin_cos_q62_reference, lambda: _trig.sin_cos_q62_reference(123456789 << 30)
    )
    assert sin_cos_q62(123456789 << 30) == _trig.sin_cos_q62_reference(123456789 << 30)
    assert counts == Counter({"mul64": 7, "mac64": 2})
    assert "opws_sin_cos_q62" in costs.TABLE["handlers"]["sin_cos"]["functions"]


def test_bias_and_set_pose_paths_are_priced() -> None:
    core = FixedOdometry(OdometryConfig.from_raw({"bias_time_ms": 2, "pose_point": 1}))
    assert core.step(0, 0) == costs.BIAS_STEP.cycles
    finish = core.step(0, 0)
    assert finish == costs.BIAS_STEP.cycles + costs.BIAS_FINISH.cycles
    core.set_pose(1, 2, 3)
    assert core.step(0, 0) == costs.step_cost(2, True).cycles + costs.set_pose_cost(True)
    assert costs.set_pose_cost(True) == costs.SET_POSE.cycles + costs.SET_POSE_CENTRE.cycles
    # the division only at the end of the estimation, and a set_pose costs its sin/cos at least
    assert costs.BIAS_FINISH.cycles > 0 and costs.SET_POSE.cycles > costs.SIN_COS.cycles


def test_every_cost_has_a_reason() -> None:
    table = costs.all_costs()
    assert {"QUAD_EDGE", "RX_COLLECT", "FRAME_ACCEPT", "STEP_EXACT_CENTRE", "SIN_COS"} <= set(table)
    for name, cost in table.items():
        assert cost.cycles >= 0 and len(cost.reason) > 20, name
        assert "measured" in cost.reason or "folded" in cost.reason or "fit" in cost.reason, name
    # the most expensive step path still uses under 2.5 % of a 168 MHz core at 1 kHz
    assert max(c.cycles for n, c in table.items() if n.startswith("STEP_")) < 4200
