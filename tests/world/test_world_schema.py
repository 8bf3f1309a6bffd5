"""Data files: built-ins load; bad fields are refused with one line naming field and range."""

from __future__ import annotations

import copy

import pytest

from firmware_model.world import (
    WorldConfigError,
    load_profile,
    load_scenario,
    profile_from_dict,
    profile_names,
    scenario_from_dict,
    scenario_names,
    seconds_to_cycles,
)

LINE = {
    "name": "t", "description": "t", "speed_mps": 0.8, "accel_mps2": 1.0,
    "segments": [{"type": "line", "to_m": [1.0, 0.0]}],
}  # fmt: skip


def test_builtins_exist_and_load():
    names = set(scenario_names())
    for need in ("paper-line-0.8", "paper-line-1.5", "straight-x", "straight-y", "alpha-path",
                 "spin", "square", "circle", "full-rate", "idle"):  # fmt: skip
        assert need in names
        load_scenario(need)
    assert {"ideal", "paper", "harsh"} <= set(profile_names())
    for name in profile_names():
        load_profile(name)


def _refused(fn, *args) -> str:
    with pytest.raises(WorldConfigError) as info:
        fn(*args)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


def test_profile_missing_unknown_out_of_range(profile_dict):
    d = profile_dict("paper")
    del d["gyro"]["arw_dpsh"]
    msg = _refused(profile_from_dict, d, "profile p")
    assert "gyro.arw_dpsh" in msg and "missing" in msg and "0..10 deg/sqrt(h)" in msg
    d = profile_dict("paper")
    d["wheels"]["x"]["diameter_eror"] = 0.01
    msg = _refused(profile_from_dict, d, "profile p")
    assert "wheels.x.diameter_eror" in msg and "unknown" in msg
    d = profile_dict("paper", encoders__y__phase_error_deg=45.0)
    msg = _refused(profile_from_dict, d, "profile p")
    assert "encoders.y.phase_error_deg" in msg and "-20..20" in msg and "45" in msg
    d = profile_dict("paper")
    del d["geometry"]
    assert "geometry" in _refused(profile_from_dict, d, "profile p")
    d = profile_dict("paper", encoders__x__direction=True)
    assert "encoders.x.direction" in _refused(profile_from_dict, d, "profile p")


def test_scenario_missing_unknown_out_of_range():
    d = copy.deepcopy(LINE)
    del d["speed_mps"]
    assert "speed_mps" in _refused(scenario_from_dict, d, "scenario s")
    d = copy.deepcopy(LINE)
    d["segments"][0]["type"] = "zigzag"
    msg = _refused(scenario_from_dict, d, "scenario s")
    assert "segments[0].type" in msg and "line|arc|spin|pause" in msg
    d = copy.deepcopy(LINE)
    d["segments"][0]["speed_mps"] = 9.0
    msg = _refused(scenario_from_dict, d, "scenario s")
    assert "segments[0].speed_mps" in msg and "0.01..5 m/s" in msg
    d = copy.deepcopy(LINE)
    d["segments"][0] = {"type": "line"}
    assert "to_m" in _refused(scenario_from_dict, d, "scenario s")
    d = copy.deepcopy(LINE)
    d["segments"] = [{"type": "arc", "radius_m": 0.2, "sweep_deg": 90, "speed_mps": 1.5}]
    assert "sqrt(accel * radius)" in _refused(scenario_from_dict, d, "scenario s")
    d = copy.deepcopy(LINE)
    d["segments"] = [{"type": "line", "by_m": [1, 0], "stop": False},
                     {"type": "line", "by_m": [0, 1]}]  # fmt: skip
    assert "tangent-continuous" in _refused(scenario_from_dict, d, "scenario s")
    d = copy.deepcopy(LINE)
    d["hardware"] = {"counts_per_rev_x": 3}
    assert "counts_per_rev_x" in _refused(scenario_from_dict, d, "scenario s")
    assert "unknown scenario" in _refused(load_scenario, "no-such-thing")


def test_seconds_to_cycles_is_exact_or_rounds_as_named():
    assert seconds_to_cycles(0.001, 168_000_000) == 168_000
    assert seconds_to_cycles(1e-4, 168_000_000) == 16_800
    with pytest.raises(ValueError):
        seconds_to_cycles(1e-9, 168_000_000)
    assert seconds_to_cycles(1e-9, 168_000_000, "floor") == 0
    assert seconds_to_cycles(1e-9, 168_000_000, "ceil") == 1
    assert seconds_to_cycles(3e-9, 168_000_000, "nearest") == 1  # 0.504 cycles
