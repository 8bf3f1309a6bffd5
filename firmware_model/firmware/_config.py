"""The configuration as raw int32 parameters, and the fixed-point constants derived from it.

Parameters, units and ranges are those of :data:`protocol.catalogue.PARAMS`; this module never
redefines them. :func:`derive` turns a configuration into the integer constants the step uses
(integer-only; it runs in the main loop when the configuration changes, never in a handler, and
uses 64x64->128 products and uint64 divisions, see docs/fixed_point.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Final

from firmware_model.firmware._intmath import (
    MASK64,
    mac32x64,
    mul32x64,
    mul64,
    shr_round,
    udiv_round,
)
from firmware_model.firmware._qformat import (
    BA64_PER_FRAD_Q50,
    BA64_PER_URAD_Q20,
    ONE_Q62,
    PI_Q61,
)
from firmware_model.firmware._trig import sin_cos_q62
from protocol.catalogue import PARAMS, param
from protocol.errors import ConfigError

#: Integration methods by the raw value of the ``integration`` parameter.
METHODS: Final = ("euler", "midpoint", "exact")
#: Counts a wheel should have rolled, by the gyro's rotation about the robot centre, while it
#: moved at most ``STALL_COUNTS``, before it is flagged as stalled (docs/firmware.md).
STALL_EXPECTED_COUNTS: Final = 64


@dataclass(frozen=True)
class OdometryConfig:
    """A complete, validated configuration: every parameter of PARAMS as its raw int32.

    Build it with :meth:`from_raw`; missing parameters take their defaults.

    Attributes:
        values: raw value by parameter name, in PARAMS order.
    """

    values: Mapping[str, int]

    @classmethod
    def from_raw(
        cls, values: Mapping[str, int] | Mapping[int, int] | None = None
    ) -> OdometryConfig:
        """Defaults overridden by ``values`` (raw ints keyed by parameter name or id).

        Raises:
            ConfigError: an unknown parameter or a value outside its range (names both).
        """
        merged = {p.name: p.default for p in PARAMS}
        items: list[tuple[str | int, int]] = list((values or {}).items())
        for key, raw in items:
            p = param(key)
            if isinstance(raw, bool) or not isinstance(raw, int) or not p.check_raw(raw):
                raise ConfigError(f"{p.name}: expected {p.range_text()}, got raw {raw!r}")
            merged[p.name] = raw
        return cls(merged)

    def replace(self, **raw: int) -> OdometryConfig:
        """A copy with some raw values changed (validated)."""
        return OdometryConfig.from_raw({**self.values, **raw})

    def by_id(self) -> dict[int, int]:
        """Raw values keyed by parameter id (the flash record's form)."""
        return {p.id: self.values[p.name] for p in PARAMS}


@dataclass(frozen=True)
class Derived:
    """Integer constants of the step, derived from one configuration.

    Attributes:
        step_us: ΔT, us.
        method: 0 euler, 1 midpoint, 2 exact.
        centre: the reported point is the robot centre.
        dir_x, dir_y: encoder directions (+1/-1).
        wheel_x_mant, wheel_x_shift: X travel per count = mant / 2^shift in STEP_Q32 units
            (``mul32x64(counts, mant, shift)`` is the travel in 2^-32 um).
        wheel_y_mant, wheel_y_shift: the same for Y.
        inv_xp_q62, inv_xq_q62, inv_yp_q62, inv_yq_q62: the reading inverse turned into
            the body frame, Q62: with ``p = d_x + l_x phi`` and ``q = d_y - l_y phi`` the body
            travel is ``s_x = inv_xp p + inv_xq q``, ``s_y = inv_yp p + inv_yq q``, where
            ``inv_xp = cos(psi) - sin(psi) tan(a)``, ``inv_xq = -sin(psi) sec(a)``,
            ``inv_yp = sin(psi) + cos(psi) tan(a)``, ``inv_yq = cos(psi) sec(a)`` (a:
            alpha_rad, psi: unit_yaw_rad). With psi = 0 they are exactly 1, 0, tan(a), sec(a).
        lever_x_um, lever_y_um: x_wheel_offset_m, y_wheel_offset_m in um.
        centre_x_um, centre_y_um: robot centre from the odometer origin, body frame, um.
        gyro_scale_q30: gyro_scale (Q2.30).
        bias_step_ba64: configured bias per step (BA64), from gyro_bias_radps.
        bias_steps: steps of start-up bias estimation (0: none, use bias_step_ba64).
        timeout_steps: steps without a gyro frame after which GYRO_TIMEOUT is set.
        inv_step_q32: 1e6 / step_us in Q32 (POS_Q24 per step -> um/s with shift 56).
        omega_q20: pi * 1e12 / step_us in Q20 (BA64 per step -> urad/s with shift 83).
        bias_out_q10: pi * 1e15 / step_us in Q10 (BA64 per step -> nrad/s with shift 73).
        stall_lever_x_um, stall_lever_y_um: each wheel's roll per radian of a rotation about
            the robot centre, um/rad (signed): ``centre_y' - l_x`` and ``l_y - n_y . centre'``
            with ``centre'`` the centre in the odometer frame and ``n_y = (cos a, sin a)``
            (the stall check's expected motion, docs/firmware.md "Encoder faults").
        stall_travel_x_q32, stall_travel_y_q32: the travel of ``STALL_EXPECTED_COUNTS``
            counts of each wheel, STEP_Q32 (the stall check's threshold).
    """

    step_us: int
    method: int
    centre: bool
    dir_x: int
    dir_y: int
    wheel_x_mant: int
    wheel_x_shift: int
    wheel_y_mant: int
    wheel_y_shift: int
    inv_xp_q62: int
    inv_xq_q62: int
    inv_yp_q62: int
    inv_yq_q62: int
    lever_x_um: int
    lever_y_um: int
    centre_x_um: int
    centre_y_um: int
    gyro_scale_q30: int
    bias_step_ba64: int
    bias_steps: int
    timeout_steps: int
    inv_step_q32: int
    omega_q20: int
    bias_out_q10: int
    stall_lever_x_um: int
    stall_lever_y_um: int
    stall_travel_x_q32: int
    stall_travel_y_q32: int

    def as_dict(self) -> dict[str, int]:
        """Every constant by name (bools as 0/1), for the vector file."""
        return {f.name: int(getattr(self, f.name)) for f in fields(self)}


def wheel_constant(diameter_um: int, k_q30: int, counts_per_rev: int) -> tuple[int, int]:
    """Travel per count pi * D * k / cpr as (mantissa, shift) in STEP_Q32 units.

    Integer-only: a 64x64->128 product pi*D*k normalised to 62 bits, a two-stage uint64
    long division by the count (quotient and remainder), and a final normalisation of the
    mantissa to [2^61, 2^62]. Relative error below 2^-60.

    Returns:
        ``(mant, shift)`` with travel_q32 = round(counts * mant / 2^shift).
    """
    dk = diameter_um * k_q30  # <= 2e5 * 1.61e9 < 2^49
    full = PI_Q61 * dk  # 128-bit product: pi * D * k * 2^61
    r = full.bit_length() - 62
    p = shr_round(full, r)  # pi * D * k = p * 2^(r - 61), p <= 2^62
    q_hi, rem = divmod(p, counts_per_rev)
    q_lo = udiv_round(rem << 32, counts_per_rev)
    q = (q_hi << 32) + q_lo  # p * 2^32 / cpr, < 2^94
    t = q.bit_length() - 62
    mant = shr_round(q, t)
    # travel per count in um: mant * 2^(t + r - 61 - 30 - 32); in 2^-32 um: shift below
    shift = 91 - r - t
    return mant, shift


def _sin_cos_urad(angle_urad: int) -> tuple[int, int]:
    """(sin, cos) in Q62 of an angle in urad (int32, |angle| < pi rad)."""
    return sin_cos_q62(mul32x64(angle_urad, BA64_PER_URAD_Q20, 20) & MASK64)


def _sec_tan(alpha_urad: int) -> tuple[int, int]:
    """(1/cos(alpha), tan(alpha)) in Q62 by Newton's reciprocal (no division)."""
    s, c = _sin_cos_urad(alpha_urad)
    y = ONE_Q62
    for _ in range(5):  # |1 - c| <= 0.005: error 0.005 -> 2.5e-5 -> 6e-10 -> 4e-19 -> LSB
        y += mul64(y, ONE_Q62 - mul64(c, y, 62), 62)
    return y, mul64(s, y, 62)


def reading_inverse(alpha_urad: int, unit_yaw_urad: int) -> tuple[int, int, int, int]:
    """The body-frame inverse of the wheel readings, Q62: ``(inv_xp, inv_xq, inv_yp, inv_yq)``.

    ``R(psi) [[1, 0], [tan(a), sec(a)]]``: the exact alpha inverse (odometer frame), then the
    rotation of the odometer frame into the body frame by the unit's yaw psi. Four products
    with one rounding each; for psi = 0 the result is exactly ``(2^62, 0, tan, sec)``, so the
    step is bit for bit what it was without the unit yaw.
    """
    sec, tan = _sec_tan(alpha_urad)
    sp, cp = _sin_cos_urad(unit_yaw_urad)
    return (
        cp - mul64(sp, tan, 62),
        -mul64(sp, sec, 62),
        sp + mul64(cp, tan, 62),
        mul64(cp, sec, 62),
    )


def stall_levers(
    alpha_urad: int, unit_yaw_urad: int, lever_x_um: int, lever_y_um: int, cx_um: int, cy_um: int
) -> tuple[int, int]:
    """Each wheel's roll per radian of a rotation about the robot centre, um/rad (signed).

    The centre ``(cx, cy)`` (body frame) into the odometer frame, ``R(-psi) c``, then the
    readings model of a rotation ``phi`` about it: ``d_x = (c'_y - l_x) phi`` and
    ``d_y = (l_y - cos(a) c'_x - sin(a) c'_y) phi``. Main-loop code: four products, each
    rounded to um; |result| < 2^22.
    """
    sp, cp = _sin_cos_urad(unit_yaw_urad)
    sa, ca = _sin_cos_urad(alpha_urad)
    ox = mac32x64(cx_um, cp, cy_um, sp, 62)
    oy = mac32x64(cy_um, cp, -cx_um, sp, 62)
    return oy - lever_x_um, lever_y_um - mac32x64(ox, ca, oy, sa, 62)


def derive(config: OdometryConfig) -> Derived:
    """The integer constants of the step for ``config`` (main-loop code, integer-only)."""
    v = config.values
    step_us = v["step_us"]
    wx = wheel_constant(v["wheel_diameter_x_m"], v["k_x"], v["counts_per_rev_x"])
    wy = wheel_constant(v["wheel_diameter_y_m"], v["k_y"], v["counts_per_rev_y"])
    inv = reading_inverse(v["alpha_rad"], v["unit_yaw_rad"])
    bias_time_us = v["bias_time_ms"] * 1000
    stall = stall_levers(
        v["alpha_rad"],
        v["unit_yaw_rad"],
        v["x_wheel_offset_m"],
        v["y_wheel_offset_m"],
        v["centre_x_m"],
        v["centre_y_m"],
    )
    return Derived(
        step_us=step_us,
        method=v["integration"],
        centre=v["pose_point"] == 1,
        dir_x=v["dir_x"],
        dir_y=v["dir_y"],
        wheel_x_mant=wx[0],
        wheel_x_shift=wx[1],
        wheel_y_mant=wy[0],
        wheel_y_shift=wy[1],
        inv_xp_q62=inv[0],
        inv_xq_q62=inv[1],
        inv_yp_q62=inv[2],
        inv_yq_q62=inv[3],
        lever_x_um=v["x_wheel_offset_m"],
        lever_y_um=v["y_wheel_offset_m"],
        centre_x_um=v["centre_x_m"],
        centre_y_um=v["centre_y_m"],
        gyro_scale_q30=v["gyro_scale"],
        bias_step_ba64=mul64(v["gyro_bias_radps"] * step_us, BA64_PER_FRAD_Q50, 50),
        bias_steps=(bias_time_us + step_us - 1) // step_us,
        timeout_steps=(v["gyro_timeout_ms"] * 1000 + step_us - 1) // step_us,
        inv_step_q32=udiv_round(10**6 << 32, step_us),
        omega_q20=udiv_round(mul64(PI_Q61, 10**12, 41), step_us),
        bias_out_q10=udiv_round(mul64(PI_Q61, 10**15, 51), step_us),
        stall_lever_x_um=stall[0],
        stall_lever_y_um=stall[1],
        stall_travel_x_q32=mul32x64(STALL_EXPECTED_COUNTS, wx[0], wx[1]),
        stall_travel_y_q32=mul32x64(STALL_EXPECTED_COUNTS, wy[0], wy[1]),
    )
