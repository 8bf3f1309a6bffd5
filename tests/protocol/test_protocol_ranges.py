"""Out-of-range values are refused with a ValueError naming the field, its range and the value."""

from __future__ import annotations

import math

import pytest

from protocol import ConfigError, Field, FieldRangeError, encode, encode_can, param


def test_scaled_field_above_range_names_field_range_and_value():
    with pytest.raises(ValueError) as info:
        encode("set_pose", {"x_m": 3000.0, "y_m": 0.0, "heading_rad": 0.0})
    text = str(info.value)
    assert isinstance(info.value, FieldRangeError)
    assert "set_pose.x_m" in text and "-2147.483648..2147.483647 m" in text and "3000.0" in text


def test_integer_field_below_range():
    with pytest.raises(FieldRangeError, match=r"ping\.token: expected 0\.\.4294967295, got -1"):
        encode("ping", {"token": -1})


def test_can_field_out_of_range():
    with pytest.raises(
        FieldRangeError, match=r"velocity\.vx_mps: expected -32\.768\.\.32\.767 m/s, got 40"
    ):
        encode_can("velocity", {"seq": 0, "vx_mps": 40, "vy_mps": 0, "omega_radps": 0})


@pytest.mark.parametrize("bad", [math.nan, math.inf, "1.0", None])
def test_non_numbers_are_refused(bad):
    with pytest.raises(FieldRangeError, match=r"set_pose\.y_m"):
        encode("set_pose", {"x_m": 0.0, "y_m": bad, "heading_rad": 0.0})


@pytest.mark.parametrize("bad", [math.nan, "1.0", None])
def test_can_non_numbers_are_refused(bad):
    with pytest.raises(FieldRangeError, match=r"velocity\.vy_mps"):
        encode_can("velocity", {"seq": 0, "vx_mps": 0, "vy_mps": bad, "omega_radps": 0})


def test_unscaled_field_refuses_fractions():
    with pytest.raises(FieldRangeError, match=r"reset\.kind: expected an integer, got 1\.5"):
        encode("reset", {"kind": 1.5})


def test_missing_and_unknown_fields_are_named():
    with pytest.raises(ValueError, match=r"missing \['token'\]"):
        encode("ping", {})
    with pytest.raises(ValueError, match=r"unknown \['tokn'\]"):
        encode("ping", {"token": 1, "tokn": 2})


def test_unknown_message_lists_valid_names():
    with pytest.raises(ValueError, match="valid: pose, velocity"):
        encode("poze", {})


def test_seq_range():
    with pytest.raises(ValueError, match=r"ping.seq: expected 0\.\.255, got 256"):
        encode("ping", {"token": 0}, seq=256)


def test_config_parameter_ranges_and_choices():
    k_x = param("k_x")
    assert k_x.to_raw(1.00654) == round(1.00654 * 2**30)
    with pytest.raises(ConfigError, match=r"k_x: expected 0\.5\.\.1\.5, got 2\.0"):
        k_x.to_raw(2.0)
    integration = param("integration")
    assert integration.to_raw("midpoint") == 1
    with pytest.raises(ConfigError, match="integration: expected 0=euler, 1=midpoint, 2=exact"):
        integration.to_raw("rk4")
    with pytest.raises(ConfigError, match="unknown parameter 'kx'"):
        param("kx")
    assert isinstance(ConfigError("x"), ValueError)


def test_a_tie_rounds_upwards_as_the_device_rounds() -> None:
    """PROTOCOL.md §1: every encoder, ours and the device's, rounds a value halfway between
    two raw integers up (towards +infinity), not to even."""
    half = Field("v", "i16", "m/s", 0.5)
    assert [half.to_raw(v) for v in (1.25, 1.75, -1.25, -1.75, 0.25, -0.25)] == [3, 4, -2, -3, 1, 0]
