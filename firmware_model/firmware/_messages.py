"""The raw field integers of the ``pose``, ``velocity`` and ``raw`` stream messages.

Each function returns exactly the dict that ``protocol.framing.encode(name, fields,
scaled=False)`` takes, with the wrapping the catalogue declares (u32 sequence and time, u16
counters) applied here, so the firmware never hands the encoder an out-of-range value.
"""

from __future__ import annotations

from firmware_model.firmware._intmath import MASK16, MASK32
from firmware_model.firmware._odometry import PoseRaw, RawTotals, VelocityRaw


def pose_fields(pose_seq: int, t_us: int, status: int, pose: PoseRaw) -> dict[str, int]:
    """Fields of ``pose``: sequence and time wrap to u32; ``status`` must be a u16.

    Raises:
        ValueError: ``status`` is not 0..0xFFFF.
    """
    if not 0 <= status <= MASK16:
        raise ValueError(f"pose.status: expected 0..65535, got {status!r}")
    return {
        "pose_seq": pose_seq & MASK32,
        "t_us": t_us & MASK32,
        "status": status,
        "x_m": pose.x_um,
        "y_m": pose.y_um,
        "heading_rad": pose.heading_ba32,
    }


def velocity_fields(pose_seq: int, velocity: VelocityRaw) -> dict[str, int]:
    """Fields of ``velocity`` (field frame, um/s and urad/s)."""
    return {
        "pose_seq": pose_seq & MASK32,
        "vx_mps": velocity.vx_umps,
        "vy_mps": velocity.vy_umps,
        "omega_radps": velocity.omega_uradps,
    }


def raw_fields(
    pose_seq: int, totals: RawTotals, gyro_ok: int, gyro_bad: int, enc_illegal: int
) -> dict[str, int]:
    """Fields of ``raw``: the free-running frame and transition counters wrap to u16."""
    return {
        "pose_seq": pose_seq & MASK32,
        "count_x": totals.count_x,
        "count_y": totals.count_y,
        "gyro_sum_rad": totals.gyro_sum_ba32,
        "gyro_ok": gyro_ok & MASK16,
        "gyro_bad": gyro_bad & MASK16,
        "enc_illegal": enc_illegal & MASK16,
    }
