"""Errors of the world model, rooted at :class:`protocol.errors.OpwsError`."""

from __future__ import annotations

from protocol.errors import OpwsError


class WorldError(OpwsError):
    """The world cannot do what was asked (e.g. a scenario resumed with a velocity jump)."""


class WorldConfigError(WorldError, ValueError):
    """A scenario, profile or hardware description with a missing, unknown or bad field.

    The message is one line naming the source, the field and its allowed range, e.g.
    ``profile paper: gyro.arw_dpsh: expected 0..10 deg/sqrt(h), got 12``.
    """
