"""Wheel travel from body motion, against closed-form kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.world import World, profile_from_dict, scenario_from_dict

CPR = 4096
D = 0.038


def _line(by: tuple[float, float], speed: float = 0.8) -> dict:
    return {
        "name": "t", "description": "t", "settle_s": 0.1, "tail_s": 0.1,
        "speed_mps": speed, "accel_mps2": 1.0,
        "segments": [{"type": "line", "by_m": list(by)}],
    }  # fmt: skip


@pytest.mark.parametrize("alpha_deg", [0.0, 0.62, -1.5])
def test_pure_x_motion_rolls_x_by_distance_and_y_by_sin_alpha(alpha_deg, profile_dict, quad):
    prof = profile_from_dict(profile_dict("ideal", geometry__alpha_deg=alpha_deg), "p")
    sc = scenario_from_dict(_line((2.0, 0.0)), "s")
    w = World(sc, prof, seed=2)
    c = w.run()
    alpha = math.radians(alpha_deg)
    assert c.end.travel_x_m == pytest.approx(2.0, abs=1e-9)
    # u_y = (-sin a, cos a): moving along +X rolls the Y wheel by -sin(a) of the distance.
    assert c.end.travel_y_m == pytest.approx(-2.0 * math.sin(alpha), abs=1e-9)
    per_count = math.pi * D / CPR
    nx, bad_x = quad(c.edge_line, c.edge_level, 0)
    ny, bad_y = quad(c.edge_line, c.edge_level, 1)
    assert bad_x == bad_y == 0
    assert abs(nx - 2.0 / per_count) <= 1.0
    assert abs(ny - (-2.0 * math.sin(alpha)) / per_count) <= 1.0


def test_pure_y_motion_rolls_y_by_cos_alpha_and_not_x(profile_dict, quad):
    prof = profile_from_dict(profile_dict("ideal", geometry__alpha_deg=2.0), "p")
    c = World(scenario_from_dict(_line((0.0, 1.5)), "s"), prof, seed=1).run()
    assert c.end.travel_x_m == pytest.approx(0.0, abs=1e-9)
    assert c.end.travel_y_m == pytest.approx(1.5 * math.cos(math.radians(2.0)), abs=1e-9)
    nx, _ = quad(c.edge_line, c.edge_level, 0)
    assert nx == 0


def test_spin_about_centre_rolls_each_wheel_by_lever_times_angle(profile_dict):
    """Rotation about O_C: travel = angle * u . (z x r), r from O_C to the contact point."""
    alpha = math.radians(0.8)
    prof = profile_from_dict(profile_dict("ideal", geometry__alpha_deg=0.8), "p")
    sc = scenario_from_dict(
        {"name": "s", "description": "s", "settle_s": 0.1, "tail_s": 0.1, "speed_mps": 0.5,
         "accel_mps2": 1.0, "segments": [{"type": "spin", "angle_deg": 250.0}]},
        "s",
    )  # fmt: skip
    w = World(sc, prof, seed=0)
    c = w.run()
    hw = w.hardware
    theta = math.radians(250.0)
    rx = (0.0 - hw.centre_x_m, hw.x_wheel_offset_m - hw.centre_y_m)
    ry = (
        hw.y_wheel_offset_m * math.cos(alpha) - hw.centre_x_m,
        hw.y_wheel_offset_m * math.sin(alpha) - hw.centre_y_m,
    )
    expect_x = theta * (1.0 * -rx[1])
    expect_y = theta * (-math.sin(alpha) * -ry[1] + math.cos(alpha) * ry[0])
    assert c.end.heading_rad == pytest.approx(theta, abs=1e-12)
    assert c.end.travel_x_m == pytest.approx(expect_x, abs=1e-9)
    assert c.end.travel_y_m == pytest.approx(expect_y, abs=1e-9)
    # O_C stays put.
    assert np.max(np.hypot(c.truth_x_c_m, c.truth_y_c_m)) < 1e-12


def test_rotation_about_odometer_origin_rolls_by_offset_times_angle(profile_dict, quad):
    """Catalogue convention: X travel = -x_wheel_offset * dtheta, Y = +y_wheel_offset * dtheta."""
    prof = profile_from_dict(profile_dict("ideal", geometry__alpha_deg=0.62), "p")
    w = World("idle", prof, seed=4, hardware={"motor_lag_s": 0.0})
    hw = w.hardware
    omega = 1.0
    cx, cy = hw.centre_x_m, hw.centre_y_m
    # O_C velocity that keeps O_R still: v_C = omega z x c; accel limits scaled so both ramp
    # together (max_accel = max_alpha * |c| by construction of the defaults).
    assert hw.max_accel_mps2 == pytest.approx(hw.max_alpha_radps2 * math.hypot(cx, cy))
    w.advance(168_000)
    w.command(-omega * cy, omega * cx, omega)
    w.advance(168_000 * 2000)  # 2 s
    w.command(0.0, 0.0, 0.0)
    c = w.advance(168_000 * 3000)
    theta = c.end.heading_rad
    assert theta > 1.9
    assert c.end.travel_x_m == pytest.approx(-hw.x_wheel_offset_m * theta, abs=1e-9)
    assert c.end.travel_y_m == pytest.approx(hw.y_wheel_offset_m * theta, abs=1e-9)
    assert math.hypot(c.end.x_r_m - (-cx), c.end.y_r_m - (-cy)) < 1e-9


def test_centre_and_odometer_origin_are_rigidly_linked():
    w = World("circle", "paper", seed=3)
    c = w.run(duration_s=6.0)
    cx, cy = w.geometry.centre_m
    h = c.truth_heading_rad
    dx = c.truth_x_c_m - c.truth_x_r_m
    dy = c.truth_y_c_m - c.truth_y_r_m
    assert np.allclose(dx, np.cos(h) * cx - np.sin(h) * cy, atol=1e-12)
    assert np.allclose(dy, np.sin(h) * cx + np.cos(h) * cy, atol=1e-12)


def test_scenario_geometry_is_followed_exactly():
    """The circle's centre path stays on the circle; the square's corners are hit."""
    c = World("circle", "ideal", seed=0).run()
    r = np.hypot(c.truth_x_c_m - 0.0, c.truth_y_c_m - 1.0)
    assert np.max(np.abs(r - 1.0)) < 1e-9
    assert c.end.heading_rad == pytest.approx(2 * math.pi, abs=1e-9)
    sq = World("square", "ideal", seed=0).run()
    pts = np.stack((sq.truth_x_c_m, sq.truth_y_c_m), axis=1)
    for corner in ((1.0, 0.0), (1.0, 1.0), (0.0, 1.0)):
        assert np.min(np.hypot(*(pts - np.array(corner)).T)) < 1e-9


def test_speed_and_acceleration_limits_hold():
    w = World("paper-line-1.5", "ideal", seed=0)
    c = w.run()
    t = c.truth_cycle / w.clock_hz
    v = np.hypot(np.diff(c.truth_x_c_m), np.diff(c.truth_y_c_m)) / np.diff(t)
    assert v.max() == pytest.approx(1.5, abs=1e-6)
    a = np.abs(np.diff(v)) / np.diff(t)[1:]
    assert a.max() <= 1.5 * (1 + 1e-6)


def test_command_follows_first_order_lag_with_acceleration_limit():
    w = World("idle", "ideal", seed=0, hardware={"motor_lag_s": 0.05, "max_accel_mps2": 2.0})
    w.command(1.0, 0.0, 0.0)
    c = w.advance(168_000 * 1000)
    t = c.truth_cycle / w.clock_hz
    v = np.diff(c.truth_x_c_m) / np.diff(t)
    tm = 0.5 * (t[1:] + t[:-1])
    # Ramp at 2 m/s^2 until the lag asks for less (error 0.1 m/s at t = 0.45 s), then exponential.
    ramp = tm < 0.44
    assert np.allclose(v[ramp], 2.0 * tm[ramp], atol=2e-4)
    late = (tm > 0.5) & (tm < 0.9)
    expect = 1.0 - 0.1 * np.exp(-(tm[late] - 0.45) / 0.05)
    assert np.allclose(v[late], expect, atol=2e-4)
