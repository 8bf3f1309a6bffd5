"""Errors of the rig, rooted in :class:`protocol.errors.OpwsError`."""

from __future__ import annotations

from protocol.errors import OpwsError


class RigError(OpwsError):
    """Something the rig cannot do (e.g. send to a board that is powered off)."""
