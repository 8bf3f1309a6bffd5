"""Geometric trajectory tracking of the paper (its Fig. 3 and 4): lines and circular arcs.

The tracker turns the measured pose of the robot centre into a body-velocity command:

- along a line, the translational velocity points from the robot towards the segment's end;
  along an arc, it follows the tangent; its magnitude follows a trapezoidal profile (cruise
  speed, acceleration limit, a stop at the end of the path);
- a PID controller on the cross-track error (distance to the line, or distance to the centre
  minus the radius for an arc) adds a velocity along the path's normal;
- the rotational velocity is the paper's formula (9): ``ω = Δθ · V / ΔS``, the remaining
  heading change times the speed over the remaining length, so heading and position arrive
  together.

All quantities are SI: m, m/s, rad, rad/s, s. The tracker is pure: feed it poses, send what it
returns (e.g. to ``opws serve``'s drive channel).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Line:
    """A straight segment from ``start`` to ``end`` (m), ending with heading ``heading_rad``."""

    start: tuple[float, float]
    end: tuple[float, float]
    heading_rad: float

    @property
    def length_m(self) -> float:
        return math.dist(self.start, self.end)


@dataclass(frozen=True)
class Arc:
    """A circular arc around ``centre`` (m) of ``radius_m``, from ``start_angle_rad`` (the
    direction from the centre to the arc's first point) over ``sweep_rad`` (+ counter-clockwise),
    ending with heading ``heading_rad``."""

    centre: tuple[float, float]
    radius_m: float
    start_angle_rad: float
    sweep_rad: float
    heading_rad: float

    @property
    def length_m(self) -> float:
        return abs(self.sweep_rad) * self.radius_m

    @property
    def end(self) -> tuple[float, float]:
        a = self.start_angle_rad + self.sweep_rad
        return (
            self.centre[0] + self.radius_m * math.cos(a),
            self.centre[1] + self.radius_m * math.sin(a),
        )


Segment = Line | Arc


@dataclass(frozen=True)
class DriveCommand:
    """Velocity of the robot centre in the robot's body frame (m/s, rad/s)."""

    vx_mps: float
    vy_mps: float
    omega_radps: float


@dataclass
class Pid:
    """A PID controller on one error signal, with a clamp on the integral (anti-windup).

    Attributes:
        kp: proportional gain, (m/s)/m.
        ki: integral gain, (m/s)/(m·s).
        kd: derivative gain, (m/s)/(m/s).
        integral_limit: bound of the integral term's contribution, m/s.
    """

    kp: float = 2.0
    ki: float = 0.5
    kd: float = 0.05
    integral_limit: float = 0.05
    _integral: float = 0.0
    _last_error: float | None = None

    def update(self, error: float, dt_s: float) -> float:
        """Control output for ``error`` after ``dt_s`` seconds."""
        if dt_s > 0:
            self._integral += error * dt_s
            if self.ki:
                bound = self.integral_limit / self.ki
                self._integral = max(-bound, min(bound, self._integral))
        derivative = 0.0
        if self._last_error is not None and dt_s > 0:
            derivative = (error - self._last_error) / dt_s
        self._last_error = error
        return self.kp * error + self.ki * self._integral + self.kd * derivative

    def reset(self) -> None:
        self._integral = 0.0
        self._last_error = None


def _wrap(angle: float) -> float:
    return math.remainder(angle, 2 * math.pi)


@dataclass
class PathTracker:
    """Tracks a path of lines and arcs with the paper's controller.

    Attributes:
        segments: the path, each segment starting where the previous one ended.
        speed_mps: cruise speed.
        accel_mps2: acceleration limit of the speed profile.
        tolerance_m: distance to the end of the path at which it is reached.
        pid: the cross-track controller.
        max_correction_mps: bound of the PID's velocity along the normal.
        hold_gain: once the path is done, the tracker holds the end pose with a proportional
            command of this gain (1/s), so a base that lags its commands comes back to it.
    """

    segments: Sequence[Segment]
    speed_mps: float = 0.8
    accel_mps2: float = 1.0
    tolerance_m: float = 0.002
    pid: Pid = field(default_factory=Pid)
    max_correction_mps: float = 0.2
    hold_gain: float = 3.0
    index: int = 0
    cross_track_m: float = 0.0
    _speed: float = 0.0
    _last_t: float | None = None

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("segments: expected at least one segment")
        if self.speed_mps <= 0 or self.accel_mps2 <= 0:
            raise ValueError("speed_mps and accel_mps2: expected > 0")

    @property
    def done(self) -> bool:
        return self.index >= len(self.segments)

    def _remaining_after(self) -> float:
        return sum(s.length_m for s in self.segments[self.index + 1 :])

    def update(self, x_m: float, y_m: float, heading_rad: float, t_s: float) -> DriveCommand:
        """The command for the pose of the robot centre measured at ``t_s``.

        Once the path is done it keeps returning the command that holds the end pose.
        """
        dt = 0.0 if self._last_t is None else max(0.0, t_s - self._last_t)
        self._last_t = t_s
        while not self.done:
            seg = self.segments[self.index]
            along, remaining, normal, cross = self._geometry(seg, x_m, y_m)
            is_last = self.index == len(self.segments) - 1
            if remaining > self.tolerance_m or (not is_last and remaining > 0):
                break
            if is_last and math.dist((x_m, y_m), seg.end) > self.tolerance_m:
                break
            self.index += 1
            self.pid.reset()
        if self.done:
            self._speed = 0.0
            return self._hold(x_m, y_m, heading_rad)
        seg = self.segments[self.index]
        along, remaining, normal, cross = self._geometry(seg, x_m, y_m)
        self.cross_track_m = cross
        total_left = remaining + self._remaining_after()
        # Trapezoidal profile: accelerate at the limit, never faster than what stops in time.
        target = min(self.speed_mps, math.sqrt(2 * self.accel_mps2 * max(total_left, 0.0)))
        if dt > 0:
            step = self.accel_mps2 * dt
            self._speed = max(self._speed - step, min(self._speed + step, target))
        else:
            self._speed = min(self._speed, target)
        speed = self._speed
        correction = -self.pid.update(cross, dt)
        correction = max(-self.max_correction_mps, min(self.max_correction_mps, correction))
        vx = speed * along[0] + correction * normal[0]
        vy = speed * along[1] + correction * normal[1]
        # Formula (9): remaining heading change times speed over remaining length.
        heading_left = _wrap(seg.heading_rad - heading_rad)
        omega = heading_left * speed / remaining if remaining > self.tolerance_m else 0.0
        c, s = math.cos(heading_rad), math.sin(heading_rad)
        return DriveCommand(c * vx + s * vy, -s * vx + c * vy, omega)

    def _hold(self, x: float, y: float, heading: float) -> DriveCommand:
        last = self.segments[-1]
        ex, ey = last.end[0] - x, last.end[1] - y
        vx, vy = self.hold_gain * ex, self.hold_gain * ey
        limit = math.sqrt(2 * self.accel_mps2 * math.hypot(ex, ey))
        norm = math.hypot(vx, vy)
        if norm > limit > 0:
            vx, vy = vx * limit / norm, vy * limit / norm
        omega = self.hold_gain * _wrap(last.heading_rad - heading)
        c, s = math.cos(heading), math.sin(heading)
        return DriveCommand(c * vx + s * vy, -s * vx + c * vy, omega)

    def _geometry(
        self, seg: Segment, x: float, y: float
    ) -> tuple[tuple[float, float], float, tuple[float, float], float]:
        """(unit direction of travel, remaining length, unit normal, signed cross-track error)."""
        if isinstance(seg, Line):
            (x0, y0), (x1, y1) = seg.start, seg.end
            length = seg.length_m
            ux, uy = (x1 - x0) / length, (y1 - y0) / length
            nx, ny = -uy, ux  # left of the line
            cross = (x - x0) * nx + (y - y0) * ny
            remaining = (x1 - x) * ux + (y1 - y) * uy
            # Head for the end point (the paper's rule), which also pulls onto the line.
            dx, dy = x1 - x, y1 - y
            dist = math.hypot(dx, dy)
            direction = (dx / dist, dy / dist) if dist > 1e-9 else (ux, uy)
            return direction, max(remaining, 0.0), (nx, ny), cross
        cx, cy = seg.centre
        angle = math.atan2(y - cy, x - cx)
        radial = (math.cos(angle), math.sin(angle))
        turn = 1.0 if seg.sweep_rad >= 0 else -1.0
        tangent = (-turn * radial[1], turn * radial[0])
        cross = math.hypot(x - cx, y - cy) - seg.radius_m
        travelled = _wrap(angle - seg.start_angle_rad) * turn
        if travelled < -math.pi / 2:
            travelled += 2 * math.pi
        remaining = max(abs(seg.sweep_rad) - travelled, 0.0) * seg.radius_m
        return tangent, remaining, radial, cross


def paper_line(speed_mps: float = 0.8) -> PathTracker:
    """The paper's test path: (0, 0, 0) to (2000 mm, 2000 mm, 0)."""
    return PathTracker([Line((0.0, 0.0), (2.0, 2.0), 0.0)], speed_mps=speed_mps)
