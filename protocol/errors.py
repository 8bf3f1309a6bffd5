"""The opws error tree.

Every package of ours raises errors from this tree, so a user can catch :class:`OpwsError` for
anything that went wrong on the link, in a frame or in a configuration. Bad arguments stay
``ValueError`` (``FieldRangeError`` is both).

::

    OpwsError
     ├── ProtocolError
     │    ├── FrameError          a byte string that is not one well-formed frame
     │    │    └── CrcError       ... because its CRC does not match
     │    └── FieldRangeError     a value that does not fit its field (also a ValueError)
     ├── ConfigError              an unknown parameter, a value out of range (also a ValueError)
     └── (host) TransportError, DeviceTimeoutError, DeviceError ...  see ``host.errors``
"""

from __future__ import annotations


class OpwsError(Exception):
    """Root of every error raised by opws."""


class ProtocolError(OpwsError):
    """A wire-protocol error: framing, CRC, field ranges."""


class FrameError(ProtocolError):
    """A byte string is not exactly one well-formed frame."""


class CrcError(FrameError):
    """A frame's CRC does not match its contents."""


class FieldRangeError(ProtocolError, ValueError):
    """A value does not fit the field it is encoded into.

    The message names the field, its range with unit, and the value, e.g.
    ``pose.x_m: expected -2147.483648..2147.483647 m, got 3000.0``.
    """


class ConfigError(OpwsError, ValueError):
    """An unknown configuration parameter or a value outside its range."""
