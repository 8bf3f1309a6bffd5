"""The dead-reckoning step in fixed point: the firmware's odometry core.

One step (every ΔT, in the timer handler) takes the two encoder counters latched at the same
instant and the sum of the gyro deltas accepted since the previous step, and computes:

1. counts -> wheel travel ``d = n * pi * D * k / cpr`` (STEP_Q32);
2. the gyro's rotation ``phi = gyro_scale * (sum - bias)`` (BA64) and in radians (RAD_Q62);
3. the odometer origin's travel from the two readings, inverting exactly
   ``d_x = o_x - l_x phi`` and ``d_y = -sin(a) o_x + cos(a) o_y + l_y phi`` in the odometer
   frame: ``o_x = d_x + l_x phi``, ``o_y = (d_y - l_y phi) / cos(a) + tan(a) o_x``
   (l_x: x_wheel_offset_m, + on the +Y side; l_y: y_wheel_offset_m, + on the +X side), then
   turned into the body frame by the unit's yaw psi: ``s = R(psi) o``; both in one 2x2
   product with the constants ``inv_*_q62`` of ``derive``;
4. the field-frame displacement ``R(theta0) s`` (euler), ``R(theta0 + phi/2) s`` (midpoint) or
   ``R(theta0 + phi/2) sinc(phi/2) s`` (exact: the SE(2) arc of a constant twist);
5. the heading ``theta1 = theta0 + phi`` (BA64, wraps), its sin/cos (kept for the next step);
6. the reported point: the odometer origin, or the robot centre ``p_R + R(theta1) c``;
7. velocities of the reported point from the unwrapped difference over the step (field frame),
   and ``omega = phi / ΔT`` (the unwrapped heading change: wrap never leaks into it).
8. the stall check: a wheel that stays still (at most ``STALL_COUNTS``) while the gyro's
   rotation about the robot centre should have rolled it ``STALL_EXPECTED_COUNTS`` counts is
   flagged (ENC_X_FAULT / ENC_Y_FAULT) until it moves again.

Every handler-facing method returns its Cortex-M4 cycle cost (``_costs``).
"""

from __future__ import annotations

import enum
from typing import Final, NamedTuple

from firmware_model.firmware import _costs
from firmware_model.firmware._config import Derived, OdometryConfig, derive
from firmware_model.firmware._errors import FixedPointOverflowError
from firmware_model.firmware._intmath import (
    INT32_MAX,
    INT32_MIN,
    INT64_MAX,
    INT64_MIN,
    MASK32,
    MASK64,
    check_i64,
    mac32x64,
    mac64,
    mul32x64,
    mul64,
    sat_i32,
    sdiv_round,
    wrap_i32,
)
from firmware_model.firmware._qformat import (
    INV6_Q62,
    INV120_Q62,
    INV5040_Q62,
    INV362880_Q62,
    ONE_Q62,
    PI_Q61,
    ba32_to_ba64,
    ba64_to_ba32,
    f32_to_ba64,
    um_to_q24,
)
from firmware_model.firmware._trig import sin_cos_q62
from protocol.catalogue import StatusFlag

_H31: Final = 1 << 31
_R24: Final = 1 << 23
_GYRO_TIMEOUT: Final = int(StatusFlag.GYRO_TIMEOUT)
_ENC_X_FAULT: Final = int(StatusFlag.ENC_X_FAULT)
_ENC_Y_FAULT: Final = int(StatusFlag.ENC_Y_FAULT)
_POSE_SET: Final = int(StatusFlag.POSE_SET)
_GYRO_DELTA: Final = _costs.GYRO_DELTA.cycles


def _mul64_checked(a: int, b: int) -> int:
    """``mul64(a, b, 62)`` written out (the helper raises when the result leaves int64)."""
    r = ((a * b >> 61) + 1) >> 1
    if not -1 <= r >> 63 <= 0:
        mul64(a, b, 62)
    return r


#: A count change above this in one step is a fault (ENC_*_FAULT), not motion: 32767 counts
#: in one ΔT is beyond any EXTI rate and is the limit of the 16-bit timer unwrap.
MAX_COUNTS_PER_STEP: Final = 32767
#: Net counts on either axis during bias estimation that restart it (the robot moved).
BIAS_MOTION_COUNTS: Final = 8
#: The gyro sum pending for one step is kept below a quarter turn; deltas beyond are refused.
MAX_PENDING_BA64: Final = 1 << 62
#: Stall check (docs/firmware.md "Encoder faults"): a wheel that has moved at most this many
#: counts (net) while the gyro's rotation about the robot centre should have rolled it by
#: ``STALL_EXPECTED_COUNTS`` counts is stalled (ENC_X_FAULT / ENC_Y_FAULT while it lasts).
STALL_COUNTS: Final = 2
#: Steps turning slower than this (|omega|, urad/s) add nothing to the stall check: gyro
#: noise and residual bias on a still robot never add up to a stall.
STALL_MIN_OMEGA_URADPS: Final = 50_000


class BiasState(enum.IntEnum):
    """Where the gyro bias comes from (visible to the host)."""

    CONFIGURED = 0  #: bias_time_ms is 0: gyro_bias_radps is used
    ESTIMATING = 1  #: averaging the still gyro over bias_time_ms; the pose is held
    ESTIMATED = 2  #: the start-up estimate is in use


_ESTIMATING: Final = BiasState.ESTIMATING  # (an enum class attribute costs a lookup per step)


class PoseRaw(NamedTuple):
    """The ``pose`` message's pose fields as raw integers."""

    x_um: int
    y_um: int
    heading_ba32: int


class VelocityRaw(NamedTuple):
    """The ``velocity`` message's fields as raw integers (field frame)."""

    vx_umps: int
    vy_umps: int
    omega_uradps: int


class RawTotals(NamedTuple):
    """The ``raw`` message's sensor totals (counters direction applied, gyro sum BA32)."""

    count_x: int
    count_y: int
    gyro_sum_ba32: int


class InternalState(NamedTuple):
    """Full-precision state: reported point and odometer origin (POS_Q24), heading (BA64)."""

    x_q24: int
    y_q24: int
    heading_ba64: int
    origin_x_q24: int
    origin_y_q24: int


class BiasStatus(NamedTuple):
    """The bias estimator as the host sees it.

    Attributes:
        state: :class:`BiasState`.
        steps_done: steps averaged so far (ESTIMATING), else the total used.
        steps_total: steps of a full estimation (0 when CONFIGURED).
        restarts: estimations restarted because the encoders moved.
        bias_nradps: bias in use, 1e-9 rad/s (the unit of gyro_bias_radps), saturated int32.
    """

    state: BiasState
    steps_done: int
    steps_total: int
    restarts: int
    bias_nradps: int


class FixedOdometry:
    """The fixed-point odometry core: feed counters and gyro deltas, get raw and SI pose.

    Pure and MCU-free: no clock, no peripherals. The device calls :meth:`add_gyro_delta` from
    the gyro receiver's sink, :meth:`step` from the ΔT timer handler, and the command handler's
    :meth:`set_pose` / :meth:`reset_pose` / :meth:`configure` from the main loop.

    Args:
        config: the configuration (defaults when ``None``).
        counts: the hardware counters at start (int32), the reference of the first step.
    """

    def __init__(self, config: OdometryConfig | None = None, counts: tuple[int, int] = (0, 0)):
        self._config = config or OdometryConfig.from_raw()
        self._d: Derived = derive(self._config)
        self._cx = wrap_i32(counts[0])
        self._cy = wrap_i32(counts[1])
        self._xr = 0  # odometer origin, POS_Q24
        self._yr = 0
        self._th = 0  # heading, BA64
        self._sin, self._cos = 0, ONE_Q62
        self._px = 0  # reported point, POS_Q24
        self._py = 0
        self._vel = (0, 0, 0)  # VelocityRaw's fields (built when asked for)
        self._pending = 0  # gyro sum since the last step, BA64 (signed)
        self._pending_frames = 0
        self._gyro_sum = 0  # raw gyro total, BA64 (uint64)
        self._silent = 0
        self._pending_pose: tuple[int, int, int] | None = None
        self.steps = 0
        #: count jumps refused (above MAX_COUNTS_PER_STEP), per axis
        self.count_jumps = [0, 0]
        #: gyro words refused by the conversion, and deltas refused by the pending limit
        self.gyro_refused = 0
        self._enc_latched = [False, False]
        self._pose_set_latched = False
        #: stall check per axis: net counts and expected travel (STEP_Q32) since the wheel
        #: last moved, and whether it is stalled now
        self._stall_moved = [0, 0]
        self._stall_travel = [0, 0]
        self._stalled = [False, False]
        self._stall_clean = True  # all of the above 0: two rolling wheels change nothing
        #: wheels found stalled (each onset counted once), per axis
        self.stalls = [0, 0]
        self._bias_state = BiasState.CONFIGURED
        self._bias_step = self._d.bias_step_ba64
        self._bias_sum = 0
        self._bias_done = 0
        self._bias_net = [0, 0]
        self._bias_restarts = 0
        if self._d.bias_steps:
            self._start_bias()
        self._set_costs()
        # The odometer origin starts at (0, 0, 0); the reported point is where it is from the
        # start (not (0, 0) until the first running step, which made a velocity spike).
        self._px, self._py = self._reported_point()

    def _reported_point(self) -> tuple[int, int]:
        """The reported point of the current origin and heading (POS_Q24), as ``step`` has it."""
        d = self._d
        if not d.centre:
            return self._xr, self._yr
        sn, cs = self._sin, self._cos
        return (
            self._xr + mac32x64(d.centre_x_um, cs, -d.centre_y_um, sn, 38),
            self._yr + mac32x64(d.centre_x_um, sn, d.centre_y_um, cs, 38),
        )

    # ---- configuration (main loop) ---------------------------------------------------------

    @property
    def config(self) -> OdometryConfig:
        return self._config

    @property
    def derived(self) -> Derived:
        """The integer constants in use."""
        return self._d

    def configure(self, config: OdometryConfig) -> None:
        """Use a new configuration from the next step on; the pose is kept.

        Bias: bias_time_ms 0 selects gyro_bias_radps; a non-zero bias_time_ms starts (or
        restarts) an estimation unless one has completed, whose value is kept (rescaled if
        step_us changed).
        """
        old_step = self._d.step_us
        self._config = config
        self._d = derive(config)
        self._stall_moved = [0, 0]
        self._stall_travel = [0, 0]
        self._stalled = [False, False]
        self._stall_clean = True  # all of the above 0: two rolling wheels change nothing
        if not self._d.bias_steps:
            self._bias_state = BiasState.CONFIGURED
            self._bias_step = self._d.bias_step_ba64
        elif self._bias_state == BiasState.ESTIMATED:
            if self._d.step_us != old_step:
                self._bias_step = sdiv_round(self._bias_step * self._d.step_us, old_step)
        else:
            self._start_bias()
        self._set_costs()
        # The reported point follows a new centre at once (no velocity spike at the next step).
        self._px, self._py = self._reported_point()

    def _set_costs(self) -> None:
        d = self._d
        self._cost_run = _costs.step_cost(d.method, d.centre).cycles
        self._cost_bias = _costs.BIAS_STEP.cycles
        self._cost_pose = _costs.set_pose_cost(d.centre)

    def start_bias_estimation(self) -> None:
        """Start a new bias estimation over bias_time_ms (``reset`` kind BIAS).

        Raises:
            ValueError: bias_time_ms is 0 in the configuration.
        """
        if not self._d.bias_steps:
            raise ValueError("bias_time_ms is 0: set it before asking for a bias estimation")
        self._start_bias()

    def _start_bias(self) -> None:
        self._bias_state = BiasState.ESTIMATING
        self._bias_sum = 0
        self._bias_done = 0
        self._bias_net = [0, 0]

    # ---- commands (main loop) --------------------------------------------------------------

    def set_pose(self, x_um: int, y_um: int, heading_ba32: int) -> None:
        """Set the reported point's pose (wire units); applied at the start of the next step.

        Raises:
            ValueError: a value outside int32.
        """
        for name, value in (("x_um", x_um), ("y_um", y_um), ("heading_ba32", heading_ba32)):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"set_pose.{name}: expected an int, got {value!r}")
            if not INT32_MIN <= value <= INT32_MAX:
                raise ValueError(f"set_pose.{name}: expected int32, got {value}")
        self._pending_pose = (x_um, y_um, heading_ba32)

    def reset_pose(self) -> None:
        """Zero the reported pose (``reset`` kind POSE); applied at the next step."""
        self.set_pose(0, 0, 0)

    def reset_counts(self, count_x: int, count_y: int) -> None:
        """Take new counter references (after a decoder restart); no motion is integrated."""
        self._cx = wrap_i32(count_x)
        self._cy = wrap_i32(count_y)

    # ---- gyro (receiver sink, RX handler) --------------------------------------------------

    def add_gyro_delta(self, delta_ba64: int) -> int:
        """Add one accepted gyro yaw delta (signed BA64) to the next step; return cycles."""
        total = self._pending + delta_ba64
        if -MAX_PENDING_BA64 < total < MAX_PENDING_BA64:
            self._pending = total
            self._pending_frames += 1
        else:
            self.gyro_refused += 1
        return _GYRO_DELTA

    def add_gyro_word(self, word: int) -> int:
        """Convert a float32 yaw word (uint32 bits) and add it; refused words are counted."""
        delta = f32_to_ba64(word & 0xFFFFFFFF)
        if delta is None:
            self.gyro_refused += 1
            return _costs.F32_TO_BA64.cycles
        return _costs.F32_TO_BA64.cycles + self.add_gyro_delta(delta)

    # ---- the step (ΔT timer handler) -------------------------------------------------------

    def _step_inputs(self, count_x: int, count_y: int) -> tuple[int, int, int, int]:
        """The start of every step: a pending set_pose, the counters' deltas, the gyro sum.

        Wraps the latched counters to int32 and takes their deltas since the last step (a
        delta beyond ``MAX_COUNTS_PER_STEP`` is a count jump: counted, latched as an encoder
        fault, and taken as 0), applies the axis directions, and takes the gyro delta
        accumulated since the last step.

        Returns:
            ``(cycles, nx, ny, g)``: the set_pose cycles (0 without one), the X and Y count
            deltas (counts), the gyro delta (BA64).
        """
        d = self._d
        cycles = 0
        if self._pending_pose is not None:
            self._apply_pose()
            cycles += self._cost_pose
        # wrap_i32 written out
        count_x = ((count_x + _H31) & MASK32) - _H31
        count_y = ((count_y + _H31) & MASK32) - _H31
        nx = ((count_x - self._cx + _H31) & MASK32) - _H31
        ny = ((count_y - self._cy + _H31) & MASK32) - _H31
        self._cx, self._cy = count_x, count_y
        if not -MAX_COUNTS_PER_STEP <= nx <= MAX_COUNTS_PER_STEP:
            self.count_jumps[0] += 1
            self._enc_latched[0] = True
            nx = 0
        if not -MAX_COUNTS_PER_STEP <= ny <= MAX_COUNTS_PER_STEP:
            self.count_jumps[1] += 1
            self._enc_latched[1] = True
            ny = 0
        g = self._pending
        self._pending = 0
        self._silent = 0 if self._pending_frames else self._silent + 1
        self._pending_frames = 0
        self._gyro_sum = (self._gyro_sum + g) & MASK64
        self.steps += 1
        return cycles, nx * d.dir_x, ny * d.dir_y, g

    def step(self, count_x: int, count_y: int) -> int:
        """One ΔT step with the counters latched at its end (hardware sense, int32).

        :meth:`step_reference` with the integer helpers written out: the same operations,
        roundings and int32/int64 range checks in the same order (a failing check calls the
        helper, which raises its own error), bit for bit; tests compare the two. The C port
        follows :meth:`step_reference`.

        Two forms here are chosen for the compiled build, where a product of two int64 is a
        heap-allocated bignum and a value below 2^62 a machine word: the round half up
        ``(p + 2^(s-1)) >> s`` is written ``((p >> (s - 1)) + 1) >> 1`` (the same value:
        ``_intmath.shr_round``; the + 1 acts on the shifted word, not on the bignum), and the
        int64 check ``INT64_MIN <= v <= INT64_MAX`` is written ``-1 <= v >> 63 <= 0`` (the
        same test; no bignum comparison for a value that fits a word).

        Returns:
            The cycles this step took (its path: method, reported point, set_pose, bias).
        """
        d = self._d
        cycles, nx, ny, g = self._step_inputs(count_x, count_y)
        if self._bias_state is _ESTIMATING:
            return cycles + self._bias_step_update(g, nx, ny)

        a = d.gyro_scale_q30
        b = g - self._bias_step
        phi = ((a * b >> 29) + 1) >> 1  # BA64 delta
        if not (INT32_MIN <= a <= INT32_MAX and -1 <= phi >> 63 <= 0):
            mul32x64(a, b, 30)
        phi_rad = ((phi * PI_Q61 >> 61) + 1) >> 1  # RAD_Q62
        if not -1 <= phi_rad >> 63 <= 0:
            mul64(phi, PI_Q61, 62)
        sh = d.wheel_x_shift
        m = d.wheel_x_mant
        dx = ((nx * m >> (sh - 1)) + 1) >> 1  # STEP_Q32
        if not (INT32_MIN <= nx <= INT32_MAX and -1 <= dx >> 63 <= 0):
            mul32x64(nx, m, sh)
        sh = d.wheel_y_shift
        m = d.wheel_y_mant
        dy = ((ny * m >> (sh - 1)) + 1) >> 1
        if not (INT32_MIN <= ny <= INT32_MAX and -1 <= dy >> 63 <= 0):
            mul32x64(ny, m, sh)
        a = d.lever_x_um
        t = ((a * phi_rad >> 29) + 1) >> 1
        if not (INT32_MIN <= a <= INT32_MAX and -1 <= t >> 63 <= 0):
            mul32x64(a, phi_rad, 30)
        p = dx + t
        a = d.lever_y_um
        t = ((a * phi_rad >> 29) + 1) >> 1
        if not (INT32_MIN <= a <= INT32_MAX and -1 <= t >> 63 <= 0):
            mul32x64(a, phi_rad, 30)
        q = dy - t
        b, c = d.inv_xp_q62, d.inv_xq_q62
        sx = (((p * b + q * c) >> 61) + 1) >> 1
        if not -1 <= sx >> 63 <= 0:
            mac64(p, b, q, c, 62)
        b, c = d.inv_yq_q62, d.inv_yp_q62
        sy = (((q * b + p * c) >> 61) + 1) >> 1
        if not -1 <= sy >> 63 <= 0:
            mac64(q, b, p, c, 62)
        th0 = self._th
        method = d.method
        if method == 0:
            sn, cs = self._sin, self._cos
        else:
            sn, cs = sin_cos_q62(th0 + (phi >> 1))
            if method == 2:
                h = phi_rad >> 1
                h2 = _mul64_checked(h, h)
                f = INV5040_Q62 - _mul64_checked(h2, INV362880_Q62)
                f = INV120_Q62 - _mul64_checked(h2, f)
                f = INV6_Q62 - _mul64_checked(h2, f)
                f = ONE_Q62 - _mul64_checked(h2, f)
                sx = _mul64_checked(sx, f)
                sy = _mul64_checked(sy, f)
        u = (((sx * cs - sy * sn) >> 69) + 1) >> 1  # STEP_Q32 * Q62 >> 70 -> POS_Q24
        if not -1 <= u >> 63 <= 0:
            mac64(sx, cs, -sy, sn, 70)
        v = (((sx * sn + sy * cs) >> 69) + 1) >> 1
        if not -1 <= v >> 63 <= 0:
            mac64(sx, sn, sy, cs, 70)
        xr = self._xr + u
        yr = self._yr + v
        if not (-1 <= xr >> 63 <= 0 and -1 <= yr >> 63 <= 0):
            raise FixedPointOverflowError("odometer position left the int64 range")
        self._xr, self._yr = xr, yr
        th1 = (th0 + phi) & MASK64
        self._th = th1
        sn, cs = sin_cos_q62(th1)
        self._sin, self._cos = sn, cs
        if d.centre:
            a, c = d.centre_x_um, d.centre_y_um
            if not (INT32_MIN <= a <= INT32_MAX and INT32_MIN <= -c <= INT32_MAX):
                mac32x64(a, cs, -c, sn, 38)
            u = (((a * cs - c * sn) >> 37) + 1) >> 1
            if not -1 <= u >> 63 <= 0:
                mac32x64(a, cs, -c, sn, 38)
            if not INT32_MIN <= c <= INT32_MAX:
                mac32x64(a, sn, c, cs, 38)
            v = (((a * sn + c * cs) >> 37) + 1) >> 1
            if not -1 <= v >> 63 <= 0:
                mac32x64(a, sn, c, cs, 38)
            px = xr + u
            py = yr + v
            if not (-1 <= px >> 63 <= 0 and -1 <= py >> 63 <= 0):
                raise FixedPointOverflowError("reported point left the int64 range")
        else:
            px, py = xr, yr
        inv = d.inv_step_q32
        ex = px - self._px
        if not -1 <= ex >> 63 <= 0:
            check_i64(ex)
        vx = ((ex * inv >> 55) + 1) >> 1
        if not -1 <= vx >> 63 <= 0:
            mul64(ex, inv, 56)
        ey = py - self._py
        if not -1 <= ey >> 63 <= 0:
            check_i64(ey)
        vy = ((ey * inv >> 55) + 1) >> 1
        if not -1 <= vy >> 63 <= 0:
            mul64(ey, inv, 56)
        om = d.omega_q20
        w = ((phi * om >> 82) + 1) >> 1
        if not -1 <= w >> 63 <= 0:
            mul64(phi, om, 83)
        self._vel = (
            INT32_MAX if vx > INT32_MAX else INT32_MIN if vx < INT32_MIN else vx,
            INT32_MAX if vy > INT32_MAX else INT32_MIN if vy < INT32_MIN else vy,
            INT32_MAX if w > INT32_MAX else INT32_MIN if w < INT32_MIN else w,
        )
        self._px, self._py = px, py
        if (
            not self._stall_clean
            or -STALL_COUNTS <= nx <= STALL_COUNTS
            or -STALL_COUNTS <= ny <= STALL_COUNTS
        ):
            self._stall_check(nx, ny, phi_rad, w)
        return cycles + self._cost_run

    def step_reference(self, count_x: int, count_y: int) -> int:
        """:meth:`step` written with the integer helpers, as the C port follows it."""
        d = self._d
        cycles, nx, ny, g = self._step_inputs(count_x, count_y)
        if self._bias_state is _ESTIMATING:
            return cycles + self._bias_step_update(g, nx, ny)

        phi = mul32x64(d.gyro_scale_q30, g - self._bias_step, 30)  # BA64 delta
        phi_rad = mul64(phi, PI_Q61, 62)  # RAD_Q62
        dx = mul32x64(nx, d.wheel_x_mant, d.wheel_x_shift)  # STEP_Q32
        dy = mul32x64(ny, d.wheel_y_mant, d.wheel_y_shift)
        p = dx + mul32x64(d.lever_x_um, phi_rad, 30)  # readings without the rotation's roll
        q = dy - mul32x64(d.lever_y_um, phi_rad, 30)
        sx = mac64(p, d.inv_xp_q62, q, d.inv_xq_q62, 62)  # body-frame travel of O_R
        sy = mac64(q, d.inv_yq_q62, p, d.inv_yp_q62, 62)
        th0 = self._th
        if d.method == 0:
            sn, cs = self._sin, self._cos
        else:
            sn, cs = sin_cos_q62(th0 + (phi >> 1))
            if d.method == 2:
                h = phi_rad >> 1
                h2 = mul64(h, h, 62)
                f = INV5040_Q62 - mul64(h2, INV362880_Q62, 62)
                f = INV120_Q62 - mul64(h2, f, 62)
                f = INV6_Q62 - mul64(h2, f, 62)
                f = ONE_Q62 - mul64(h2, f, 62)
                sx = mul64(sx, f, 62)
                sy = mul64(sy, f, 62)
        xr = self._xr + mac64(sx, cs, -sy, sn, 70)  # STEP_Q32 * Q62 >> 70 -> POS_Q24
        yr = self._yr + mac64(sx, sn, sy, cs, 70)
        if not (INT64_MIN <= xr <= INT64_MAX and INT64_MIN <= yr <= INT64_MAX):
            raise FixedPointOverflowError("odometer position left the int64 range")
        self._xr, self._yr = xr, yr
        th1 = (th0 + phi) & MASK64
        self._th = th1
        sn, cs = sin_cos_q62(th1)
        self._sin, self._cos = sn, cs
        if d.centre:
            px = xr + mac32x64(d.centre_x_um, cs, -d.centre_y_um, sn, 38)
            py = yr + mac32x64(d.centre_x_um, sn, d.centre_y_um, cs, 38)
            if not (INT64_MIN <= px <= INT64_MAX and INT64_MIN <= py <= INT64_MAX):
                raise FixedPointOverflowError("reported point left the int64 range")
        else:
            px, py = xr, yr
        w = mul64(phi, d.omega_q20, 83)
        self._vel = (
            sat_i32(mul64(check_i64(px - self._px), d.inv_step_q32, 56)),
            sat_i32(mul64(check_i64(py - self._py), d.inv_step_q32, 56)),
            sat_i32(w),
        )
        self._px, self._py = px, py
        self._stall_check(nx, ny, phi_rad, w)
        return cycles + self._cost_run

    def _stall_check(self, nx: int, ny: int, phi_rad: int, omega_uradps: int) -> None:
        """The stall check of a running step (after the velocities): per wheel, the net
        counts since it last moved and the travel the gyro's rotation about the robot centre
        should have rolled it (``|stall_lever * phi|``, STEP_Q32, on steps turning at least
        ``STALL_MIN_OMEGA_URADPS``); stalled once that reaches ``stall_travel``. A wheel that
        moves more than ``STALL_COUNTS`` starts afresh (and is no longer stalled).

        Integer-only; no product leaves int64 (|lever| < 2^22, |phi_rad| < 2^63).
        """
        d = self._d
        turning = omega_uradps >= STALL_MIN_OMEGA_URADPS or -omega_uradps >= STALL_MIN_OMEGA_URADPS
        self._stall_wheel(0, nx, d.stall_lever_x_um, d.stall_travel_x_q32, phi_rad, turning)
        self._stall_wheel(1, ny, d.stall_lever_y_um, d.stall_travel_y_q32, phi_rad, turning)
        moved = self._stall_moved
        travel = self._stall_travel
        self._stall_clean = not (moved[0] or moved[1] or travel[0] or travel[1])

    def _stall_wheel(
        self, i: int, n: int, lever_um: int, travel_max_q32: int, phi_rad: int, turning: bool
    ) -> None:
        """One wheel's part of :meth:`_stall_check`: wheel ``i`` (0 X, 1 Y) moved ``n`` counts
        this step; its stall lever (um) and the travel that makes it stalled (STEP_Q32)."""
        moved = self._stall_moved
        travel = self._stall_travel
        m = moved[i] + n
        if m > STALL_COUNTS or m < -STALL_COUNTS:
            moved[i] = 0
            travel[i] = 0
            self._stalled[i] = False
            return
        moved[i] = m
        if turning:
            e = ((lever_um * phi_rad >> 29) + 1) >> 1
            t = travel[i] + (e if e >= 0 else -e)
            if t >= travel_max_q32:
                t = travel_max_q32
                if not self._stalled[i]:
                    self._stalled[i] = True
                    self.stalls[i] += 1
            travel[i] = t

    @property
    def stalled(self) -> tuple[bool, bool]:
        """Whether the stall check holds the X and the Y wheel as stalled now."""
        return (self._stalled[0], self._stalled[1])

    def _bias_step_update(self, g: int, nx: int, ny: int) -> int:
        """A step during bias estimation: average the raw gyro; restart if the robot moved."""
        d = self._d
        self._vel = (0, 0, 0)
        net = self._bias_net
        net[0] += nx
        net[1] += ny
        if abs(net[0]) > BIAS_MOTION_COUNTS or abs(net[1]) > BIAS_MOTION_COUNTS:
            self._bias_restarts += 1
            self._start_bias()
            return self._cost_bias
        self._bias_sum = check_i64(self._bias_sum + g, "bias sum")
        self._bias_done += 1
        if self._bias_done < d.bias_steps:
            return self._cost_bias
        self._bias_step = sdiv_round(self._bias_sum, self._bias_done)
        self._bias_state = BiasState.ESTIMATED
        return self._cost_bias + _costs.BIAS_FINISH.cycles

    def _apply_pose(self) -> None:
        assert self._pending_pose is not None
        x_um, y_um, heading = self._pending_pose
        self._pending_pose = None
        d = self._d
        th = ba32_to_ba64(heading)
        sn, cs = sin_cos_q62(th)
        px, py = um_to_q24(x_um), um_to_q24(y_um)
        if d.centre:
            self._xr = px - mac32x64(d.centre_x_um, cs, -d.centre_y_um, sn, 38)
            self._yr = py - mac32x64(d.centre_x_um, sn, d.centre_y_um, cs, 38)
        else:
            self._xr, self._yr = px, py
        self._th = th
        self._sin, self._cos = sn, cs
        self._px, self._py = px, py
        self._pose_set_latched = True

    # ---- outputs ---------------------------------------------------------------------------

    def pose_raw(self) -> PoseRaw:
        """The reported point's pose as the ``pose`` message's raw fields (``q24_to_um`` and
        ``ba64_to_ba32`` written out)."""
        x = (self._px + _R24) >> 24
        y = (self._py + _R24) >> 24
        return PoseRaw(
            INT32_MAX if x > INT32_MAX else INT32_MIN if x < INT32_MIN else x,
            INT32_MAX if y > INT32_MAX else INT32_MIN if y < INT32_MIN else y,
            (((((self._th & MASK64) + _H31) >> 32) + _H31) & MASK32) - _H31,
        )

    def velocity_raw(self) -> VelocityRaw:
        """The reported point's velocity over the last step, field frame, raw fields."""
        vx, vy, omega = self._vel
        return VelocityRaw(vx, vy, omega)

    def raw_totals(self) -> RawTotals:
        """Counters (direction applied) and the raw gyro sum, as the ``raw`` message has them."""
        d = self._d
        return RawTotals(
            wrap_i32(d.dir_x * self._cx), wrap_i32(d.dir_y * self._cy), ba64_to_ba32(self._gyro_sum)
        )

    def internal(self) -> InternalState:
        """The full-precision state (for golden vectors and the float comparison)."""
        return InternalState(self._px, self._py, self._th, self._xr, self._yr)

    @property
    def gyro_sum_ba64(self) -> int:
        """Raw gyro total since start, BA64 (uint64, wraps)."""
        return self._gyro_sum

    def bias(self) -> BiasStatus:
        """The bias estimator's state, steps and the bias in use (1e-9 rad/s)."""
        d = self._d
        state = self._bias_state
        nrad = sat_i32(mul64(self._bias_step, d.bias_out_q10, 73))
        return BiasStatus(state, self._bias_done, d.bias_steps, self._bias_restarts, nrad)

    @property
    def estimating(self) -> bool:
        """The core is averaging the gyro bias (the device's BIAS_ESTIMATION state)."""
        return self._bias_state is _ESTIMATING

    def flags(self) -> int:
        """The status-word flags this core owns (StatusFlag bits).

        GYRO_TIMEOUT (no accepted gyro delta for timeout_steps steps, current), ENC_X_FAULT /
        ENC_Y_FAULT (a refused count jump, latched; a stalled wheel, current), POSE_SET
        (latched).
        """
        bits = 0
        if self._silent >= self._d.timeout_steps:
            bits |= _GYRO_TIMEOUT
        if self._enc_latched[0] or self._stalled[0]:
            bits |= _ENC_X_FAULT
        if self._enc_latched[1] or self._stalled[1]:
            bits |= _ENC_Y_FAULT
        if self._pose_set_latched:
            bits |= _POSE_SET
        return bits

    def clear_latched(self) -> None:
        """Clear the latched flags (once a pose carrying them has been queued)."""
        self._enc_latched = [False, False]
        self._pose_set_latched = False
