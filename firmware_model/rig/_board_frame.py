"""The board's field frame: where ``truth.tum`` puts the world's truth of the reported point.

The board's frame has its origin at the odometer's true pose at power-on (PROTOCOL.md section
1), so the truth of the reported point (robot centre or odometer origin) moved by the inverse of
that pose compares directly with the poses the board streams.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from firmware_model.rig._output import Truth
from firmware_model.rig._tum import TumRows

F64 = npt.NDArray[np.float64]

#: The reported points, by the ``pose_point`` parameter's raw value.
POINTS = ("odometer", "centre")


class BoardFrame:
    """Truth of ``point`` (``centre`` or ``odometer``) in the board's field frame, whose
    origin is the odometer's true pose at the first sample moved (the first power-on)."""

    def __init__(self, point: str) -> None:
        if point not in POINTS:
            raise ValueError(f"point: expected centre or odometer, got {point!r}")
        self.point = point
        self.origin: tuple[float, float, float] | None = None

    def move(self, t: Truth) -> tuple[F64, F64, F64]:
        """x, y (m) and heading (rad) of the samples of ``t`` in the board's frame."""
        if self.origin is None and len(t):
            self.origin = (float(t.x_r_m[0]), float(t.y_r_m[0]), float(t.heading_rad[0]))
        x0, y0, h0 = self.origin or (0.0, 0.0, 0.0)
        px, py = (t.x_c_m, t.y_c_m) if self.point == "centre" else (t.x_r_m, t.y_r_m)
        c, s = math.cos(h0), math.sin(h0)
        dx, dy = px - x0, py - y0
        return c * dx + s * dy, -s * dx + c * dy, t.heading_rad - h0

    def tum_rows(self, t: Truth, clock_hz: int) -> TumRows:
        """The ``truth.tum`` rows of ``t`` (time in s of the rig's cycles at ``clock_hz``)."""
        x, y, h = self.move(t)
        return TumRows.of(t.cycle / clock_hz, x, y, h)
