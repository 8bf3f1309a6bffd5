"""Vectorised SE(2) helpers for constant-twist motion over one physics step."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

_SMALL = 1e-4  # below this |phi| (rad) the series forms are used (error < 1e-17)


def _ab(phi: F64) -> tuple[F64, F64]:
    """A = sin(phi)/phi and B = (1 - cos(phi))/phi, with series near zero."""
    small = np.abs(phi) < _SMALL
    safe = np.where(small, 1.0, phi)
    p2 = phi * phi
    a = np.where(small, 1.0 - p2 / 6.0 + p2 * p2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, phi / 2.0 - phi * p2 / 24.0, (1.0 - np.cos(safe)) / safe)
    return a, b


def twist_to_chord(u: F64, w: F64, phi: F64) -> tuple[F64, F64]:
    """Body-frame displacement of a step whose constant twist integrates to (u, w, phi).

    Args:
        u, w: body-frame velocity of the point times the step (m).
        phi: rotation over the step (rad).

    Returns:
        (dx, dy): displacement in the body frame at the start of the step (m).
    """
    a, b = _ab(phi)
    return a * u - b * w, b * u + a * w


def chord_to_twist(dx: F64, dy: F64, phi: F64) -> tuple[F64, F64]:
    """Inverse of :func:`twist_to_chord`: the twist (u, w) that yields displacement (dx, dy)."""
    a, b = _ab(phi)
    den = a * a + b * b
    return (a * dx + b * dy) / den, (-b * dx + a * dy) / den


def twist_to_chord_1(u: float, w: float, phi: float) -> tuple[float, float]:
    """Scalar :func:`twist_to_chord` (same series switch), for single points."""
    if abs(phi) < _SMALL:
        p2 = phi * phi
        a, b = 1.0 - p2 / 6.0 + p2 * p2 / 120.0, phi / 2.0 - phi * p2 / 24.0
    else:
        a, b = math.sin(phi) / phi, (1.0 - math.cos(phi)) / phi
    return a * u - b * w, b * u + a * w
