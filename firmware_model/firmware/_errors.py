"""Errors of the firmware core, rooted in :class:`protocol.errors.OpwsError`."""

from __future__ import annotations

from protocol.errors import OpwsError


class FirmwareError(OpwsError):
    """Something the firmware core refuses or cannot do."""


class FixedPointOverflowError(FirmwareError, ArithmeticError):
    """An integer left its declared C type range (int32/int64).

    On silicon this would wrap silently; the model raises so that a design-range violation
    is found by tests instead of producing a wrong pose.
    """


class VectorMismatchError(FirmwareError):
    """A golden test vector does not reproduce bit for bit."""


class VectorFormatError(FirmwareError, ValueError):
    """A golden test-vector file is not in the documented format."""
