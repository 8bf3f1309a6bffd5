"""Errors of the MCU model, rooted at :class:`protocol.errors.OpwsError`."""

from __future__ import annotations

from protocol.errors import OpwsError


class McuError(OpwsError):
    """Something went wrong inside the microcontroller model."""


class ScheduleError(McuError, ValueError):
    """An input was scheduled in the past, out of order, or with bad values."""


class HandlerError(McuError):
    """A firmware handler broke the handler contract (bad cost, missing handler...)."""


class McuHalted(McuError):
    """The MCU stopped (power cut, watchdog reset) and cannot run any further.

    The rig restarts it by building a new :class:`~firmware_model.mcu.Mcu` with the flash
    contents of the old one (``Mcu(flash_image=old.flash.image())``).
    """
