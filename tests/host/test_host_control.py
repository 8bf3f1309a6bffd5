"""The paper's trajectory tracker on a simple kinematic robot (no device needed)."""

from __future__ import annotations

import math

import pytest

from host.control import Arc, Line, PathTracker, paper_line


def drive(
    tracker: PathTracker, *, drift=(0.0, 0.0), heading0=0.0, dt=0.01, t_max=30.0, finish=True
):
    """Integrate the commanded body velocity with a field-frame disturbance ``drift`` (m/s)."""
    x = y = 0.0
    h = heading0
    worst = 0.0
    t = 0.0
    while t < t_max:
        cmd = tracker.update(x, y, h, t)
        if tracker.done:
            return x, y, h, worst, t
        c, s = math.cos(h), math.sin(h)
        vx = c * cmd.vx_mps - s * cmd.vy_mps + drift[0]
        vy = s * cmd.vx_mps + c * cmd.vy_mps + drift[1]
        x, y, h = x + vx * dt, y + vy * dt, h + cmd.omega_radps * dt
        worst = max(worst, abs(tracker.cross_track_m))
        t += dt
    if finish:
        raise AssertionError(f"not done after {t_max} s at ({x:.3f}, {y:.3f})")
    return x, y, h, worst, t


def test_paper_line_reaches_the_goal_on_the_line():
    x, y, _, worst, t = drive(paper_line(0.8))
    assert math.dist((x, y), (2.0, 2.0)) <= 0.002
    assert worst < 1e-9  # nothing pushes it off the line
    # 2.83 m at 0.8 m/s with 1 m/s² ramps: about 4.3 s.
    assert 3.5 < t < 6.0


def test_pid_holds_the_line_against_a_sideways_drift():
    drift = (0.03, -0.03)  # 4 cm/s across the 45° line
    tracker = paper_line(0.8)
    x, y, _, worst, _ = drive(tracker, drift=drift)
    assert math.dist((x, y), (2.0, 2.0)) <= 0.002
    assert worst < 0.03  # bounded while the integral builds up
    untracked = PathTracker([Line((0, 0), (2, 2), 0.0)], pid=type(tracker.pid)(kp=0, ki=0, kd=0))
    _, _, _, worst_open, _ = drive(untracked, drift=drift, t_max=4.0, finish=False)
    assert worst_open > 2 * worst  # the controller, not luck, keeps it close


def test_heading_arrives_with_the_position_formula_9():
    tracker = PathTracker([Line((0, 0), (2, 0), math.pi / 2)], speed_mps=0.5)
    x, y, h, _, _ = drive(tracker)
    assert math.dist((x, y), (2.0, 0.0)) <= 0.002
    assert abs(math.remainder(h - math.pi / 2, 2 * math.pi)) < 0.02


def test_arc_is_followed_at_its_radius():
    arc = Arc(
        centre=(0.0, 1.0),
        radius_m=1.0,
        start_angle_rad=-math.pi / 2,
        sweep_rad=math.pi,
        heading_rad=0.0,
    )
    tracker = PathTracker([arc], speed_mps=0.5)
    x, y, _, worst, _ = drive(tracker)
    assert math.dist((x, y), (0.0, 2.0)) <= 0.003
    assert worst < 0.01


def test_after_the_end_it_holds_the_end_pose():
    tracker = paper_line(0.8)
    drive(tracker)
    # Pushed 5 cm past the end, the hold command points back at it.
    cmd = tracker.update(2.05, 2.05, 0.0, 100.0)
    assert cmd.vx_mps < 0 and cmd.vy_mps < 0
    assert tracker.update(2.0, 2.0, 0.0, 100.1) == type(cmd)(0.0, 0.0, 0.0)


def test_bad_arguments():
    with pytest.raises(ValueError, match="segments"):
        PathTracker([])
    with pytest.raises(ValueError, match="speed_mps"):
        PathTracker([Line((0, 0), (1, 0), 0.0)], speed_mps=0)
