"""The message catalogue: the single source of truth for every byte on the host link.

Everything else is derived from the tables here: the struct layouts of the codec, the CAN frames
and ``opws.dbc``, the test vectors, and the generated tables of ``PROTOCOL.md``. Change a message
here, run ``opws protocol-files``, and the documents follow.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Final, Literal

from protocol.errors import ConfigError
from protocol.fields import BINARY_ANGLE_32_RAD, STRUCT_CODES, Field

#: Major protocol version: byte 2 of every frame. A decoder refuses frames of another major.
PROTOCOL_MAJOR: Final = 1
#: Minor protocol version: messages may grow at the end; older decoders ignore extra bytes.
#: 1.1 added the VALUE_CLAMPED status bit and the CAN frames pose_sync and raw_counts.
PROTOCOL_MINOR: Final = 1

Direction = Literal["to_host", "to_device"]


@dataclass(frozen=True)
class Message:
    """One serial message type.

    Attributes:
        name: lowercase name used in the API, the CLI and the test vectors.
        type_id: byte 4 of the frame.
        direction: ``to_host`` (device -> host) or ``to_device`` (host -> device).
        fields: payload fields in wire order (little-endian, no padding).
        doc: what the message is for.
        replies: for requests, the messages the device answers with.
    """

    name: str
    type_id: int
    direction: Direction
    fields: tuple[Field, ...]
    doc: str
    replies: tuple[str, ...] = ()
    struct: struct.Struct = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        codes = "".join(STRUCT_CODES[f.kind] for f in self.fields)
        object.__setattr__(self, "struct", struct.Struct("<" + codes))

    @property
    def size(self) -> int:
        """Payload length in bytes."""
        return self.struct.size

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)


# --------------------------------------------------------------------------------------------
# Status word of every pose (u16)
# --------------------------------------------------------------------------------------------


class DeviceState(enum.IntEnum):
    """Device state, bits 0-1 of the status word."""

    BOOT = 0
    BIAS_ESTIMATION = 1
    READY = 2
    FAULT = 3


class StatusFlag(enum.IntFlag):
    """Flag bits 2-15 of the status word (bits 0-1 hold the :class:`DeviceState`).

    "Since the last pose" flags are latched by the firmware when the event happens and cleared
    once a pose carrying them has been queued for transmission.
    """

    GYRO_TIMEOUT = 1 << 2
    GYRO_FRAME_BAD = 1 << 3
    GYRO_STATUS = 1 << 4
    ENC_X_FAULT = 1 << 5
    ENC_Y_FAULT = 1 << 6
    CONFIG_DEFAULTS = 1 << 7
    CONFIG_UNSAVED = 1 << 8
    POSE_SET = 1 << 9
    TX_OVERFLOW = 1 << 10
    GYRO_SEQ_GAP = 1 << 11
    VALUE_CLAMPED = 1 << 12


#: What each status flag means (used by the specification and tools).
FLAG_DOCS: Final[Mapping[StatusFlag, str]] = {
    StatusFlag.GYRO_TIMEOUT: "no valid gyro frame for longer than gyro_timeout_ms (a fault)",
    StatusFlag.GYRO_FRAME_BAD: "since the last pose: a gyro frame failed CRC/sequence/length",
    StatusFlag.GYRO_STATUS: "the gyro's own status byte reports a sensor fault",
    StatusFlag.ENC_X_FAULT: "since the last pose: illegal A/B transition or count jump on the X "
    "encoder; and while the X wheel is stalled (no count while the gyro turns the robot)",
    StatusFlag.ENC_Y_FAULT: "since the last pose: illegal A/B transition or count jump on the Y "
    "encoder; and while the Y wheel is stalled (no count while the gyro turns the robot)",
    StatusFlag.CONFIG_DEFAULTS: "both flash slots were invalid at boot: running on defaults",
    StatusFlag.CONFIG_UNSAVED: "the configuration in RAM differs from the saved one",
    StatusFlag.POSE_SET: "the pose was set or reset by a command since the last pose",
    StatusFlag.TX_OVERFLOW: "since the last pose: stream frames were dropped (link too slow)",
    StatusFlag.GYRO_SEQ_GAP: "since the last pose: gyro sequence counter skipped frames",
    StatusFlag.VALUE_CLAMPED: "a value of this pose's group did not fit its field and was "
    "clamped to the field's limit: a position beyond ±2147.483647 m, a velocity beyond its "
    "field (serial ±2147 m/s; CAN ±32.767 m/s or rad/s); since 1.1",
}


STATE_MASK: Final = 0x0003
#: Bits no version 1.1 device sets; a host treats them as reserved.
STATUS_RESERVED_MASK: Final = 0xE000


def status_text(status: int) -> str:
    """Human form of a status word: state, then flags, e.g. ``READY|POSE_SET``.

    Called per pose by recorders and decoders: each word's text is built once and kept (a
    status word has 16 bits, so the table is bounded).
    """
    text = _STATUS_TEXT.get(status)
    if text is None:
        if not 0 <= status <= 0xFFFF:
            return _status_text(status)
        text = _STATUS_TEXT[status] = _status_text(status)
    return text


def _status_text(status: int) -> str:
    parts = [_STATE_NAMES[status & STATE_MASK]]
    parts += [name for bit, name in _FLAG_NAMES if status & bit]
    if status & STATUS_RESERVED_MASK:
        parts.append(f"RESERVED_0x{status & STATUS_RESERVED_MASK:04X}")
    return "|".join(parts)


_STATE_NAMES: Final = {int(s): s.name for s in DeviceState}
_FLAG_NAMES: Final = tuple((int(flag), flag.name or "") for flag in StatusFlag)
_STATUS_TEXT: Final[dict[int, str]] = {}


# --------------------------------------------------------------------------------------------
# Error codes of NACK
# --------------------------------------------------------------------------------------------


class ErrorCode(enum.IntEnum):
    """Why the device refused a request (``nack.error``)."""

    UNKNOWN_TYPE = 1
    BAD_LENGTH = 2
    UNKNOWN_PARAM = 3
    OUT_OF_RANGE = 4
    BUSY = 5
    READ_ONLY = 6
    FLASH_ERROR = 7
    BAD_STATE = 8
    BAD_VALUE = 9


#: What each error code means (used by the specification and tools).
ERROR_DOCS: Final[Mapping[ErrorCode, str]] = {
    ErrorCode.UNKNOWN_TYPE: "the request type is not one this device implements",
    ErrorCode.BAD_LENGTH: "the payload is shorter than the request needs",
    ErrorCode.UNKNOWN_PARAM: "no configuration parameter has this id",
    ErrorCode.OUT_OF_RANGE: "the value is outside the parameter's (or field's) range",
    ErrorCode.BUSY: "the device is saving to flash; retry after the ACK of the save",
    ErrorCode.READ_ONLY: "the parameter cannot be written",
    ErrorCode.FLASH_ERROR: "programming or verifying the flash failed",
    ErrorCode.BAD_STATE: "not possible in the current state (e.g. bias estimation while moving)",
    ErrorCode.BAD_VALUE: "a value in range but not allowed (e.g. an enum gap)",
}


# --------------------------------------------------------------------------------------------
# Serial messages
# --------------------------------------------------------------------------------------------

_RAD: Final = BINARY_ANGLE_32_RAD


def _pose_fields() -> tuple[Field, ...]:
    return (
        Field("x_m", "i32", "m", 1e-6, doc="X of the reported point in the field frame"),
        Field("y_m", "i32", "m", 1e-6, doc="Y of the reported point in the field frame"),
        Field(
            "heading_rad",
            "i32",
            "rad",
            _RAD,
            wrap=True,
            doc="heading, 32-bit binary angle (2^32 per turn), -pi..pi",
        ),
    )


MESSAGES: Final[tuple[Message, ...]] = (
    # ---- stream, device -> host -------------------------------------------------------------
    Message(
        "pose",
        0x01,
        "to_host",
        (
            Field(
                "pose_seq",
                "u32",
                wrap=True,
                doc="+1 per pose the device streams, wraps; a gap is a lost pose",
            ),
            Field("t_us", "u32", "us", wrap=True, doc="device time at the end of the step, wraps"),
            Field("status", "u16", doc="status word: state (bits 0-1) and flags"),
            *_pose_fields(),
        ),
        "Pose of the configured point (robot centre or odometer origin), every stream period.",
    ),
    Message(
        "velocity",
        0x02,
        "to_host",
        (
            Field("pose_seq", "u32", wrap=True, doc="pose_seq of the pose it belongs to"),
            Field("vx_mps", "i32", "m/s", 1e-6, doc="velocity X in the field frame"),
            Field("vy_mps", "i32", "m/s", 1e-6, doc="velocity Y in the field frame"),
            Field("omega_radps", "i32", "rad/s", 1e-6, doc="angular rate (unwrapped heading)"),
        ),
        "Velocity of the reported point, from the unwrapped pose over the last step.",
    ),
    Message(
        "raw",
        0x03,
        "to_host",
        (
            Field("pose_seq", "u32", wrap=True, doc="pose_seq of the pose it belongs to"),
            Field(
                "count_x",
                "i32",
                "count",
                wrap=True,
                doc="X encoder counter (x4), direction applied",
            ),
            Field(
                "count_y",
                "i32",
                "count",
                wrap=True,
                doc="Y encoder counter (x4), direction applied",
            ),
            Field(
                "gyro_sum_rad",
                "i32",
                "rad",
                _RAD,
                wrap=True,
                doc="sum of raw gyro delta angles before bias and scale, binary angle",
            ),
            Field("gyro_ok", "u16", wrap=True, doc="gyro frames accepted since boot, mod 2^16"),
            Field(
                "gyro_bad",
                "u16",
                wrap=True,
                doc="gyro frames refused since boot (CRC, length, sequence), mod 2^16",
            ),
            Field(
                "enc_illegal",
                "u16",
                wrap=True,
                doc="illegal encoder transitions since boot, both axes, mod 2^16",
            ),
        ),
        "Raw sensor totals for tuning and calibration tools.",
    ),
    # ---- responses, device -> host ----------------------------------------------------------
    Message(
        "ack",
        0x20,
        "to_host",
        (
            Field("req_type", "u8", doc="type of the request acknowledged"),
            Field("req_seq", "u8", doc="sequence byte of the request acknowledged"),
        ),
        "The request was carried out.",
    ),
    Message(
        "nack",
        0x21,
        "to_host",
        (
            Field("req_type", "u8", doc="type of the request refused"),
            Field("req_seq", "u8", doc="sequence byte of the request refused"),
            Field("error", "u8", doc="ErrorCode"),
            Field("param_id", "u16", doc="parameter concerned, 0 when none"),
        ),
        "The request was refused; nothing was changed.",
    ),
    Message(
        "pong",
        0x22,
        "to_host",
        (
            Field("req_seq", "u8", doc="sequence byte of the ping"),
            Field("token", "u32", doc="the ping's token, echoed"),
            Field("uptime_us", "u64", "us", doc="device time when the ping was handled"),
        ),
        "Answer to ping: echoes the token and gives full 64-bit device time for clock mapping.",
    ),
    Message(
        "info",
        0x23,
        "to_host",
        (
            Field("req_seq", "u8", doc="sequence byte of the request"),
            Field("protocol_major", "u8", doc="PROTOCOL_MAJOR of the device"),
            Field("protocol_minor", "u8", doc="PROTOCOL_MINOR of the device"),
            Field("fw_major", "u8", doc="firmware version, major"),
            Field("fw_minor", "u8", doc="firmware version, minor"),
            Field("fw_patch", "u8", doc="firmware version, patch"),
            Field("device_id", "u32", doc="unique device identifier"),
            Field("clock_hz", "u32", "Hz", doc="MCU core clock"),
            Field("step_us", "u16", "us", doc="dead-reckoning period ΔT"),
            Field("status", "u16", doc="current status word"),
            Field("uptime_us", "u64", "us", doc="device time when the request was handled"),
        ),
        "Identity and versions of the device.",
    ),
    Message(
        "config_value",
        0x24,
        "to_host",
        (
            Field("req_seq", "u8", doc="sequence byte of the request"),
            Field("param_id", "u16", doc="parameter id"),
            Field(
                "value",
                "i32",
                doc="raw value stored in RAM (a boot parameter's takes effect at the next boot)",
            ),
        ),
        "Value of one configuration parameter (answer to get_config and set_config).",
    ),
    # ---- requests, host -> device -----------------------------------------------------------
    Message(
        "ping",
        0x40,
        "to_device",
        (Field("token", "u32", doc="any value, echoed in the pong"),),
        "Liveness and round-trip time; the pong carries device time.",
        replies=("pong",),
    ),
    Message(
        "get_info",
        0x41,
        "to_device",
        (),
        "Ask for identity and versions.",
        replies=("info",),
    ),
    Message(
        "set_pose",
        0x42,
        "to_device",
        _pose_fields(),
        "Set the pose of the reported point. Accepted in every state; applied at the next step.",
        replies=("ack", "nack"),
    ),
    Message(
        "reset",
        0x43,
        "to_device",
        (Field("kind", "u8", hi=3, doc="ResetKind; another value: nack BAD_VALUE"),),
        "Zero the pose, re-estimate the gyro bias, reload defaults, or restart the firmware.",
        replies=("ack", "nack"),
    ),
    Message(
        "get_config",
        0x44,
        "to_device",
        (Field("param_id", "u16", doc="parameter id"),),
        "Read one configuration parameter.",
        replies=("config_value", "nack"),
    ),
    Message(
        "set_config",
        0x45,
        "to_device",
        (
            Field("param_id", "u16", doc="parameter id"),
            Field("value", "i32", doc="raw value (see the parameter table)"),
        ),
        "Write one configuration parameter in RAM (validated; save_config makes it persist).",
        replies=("config_value", "nack"),
    ),
    Message(
        "save_config",
        0x46,
        "to_device",
        (),
        "Write the configuration to flash (the older of two slots). ACK once it is verified.",
        replies=("ack", "nack"),
    ),
    Message(
        "set_stream",
        0x47,
        "to_device",
        (
            Field(
                "divider",
                "u16",
                hi=1000,
                doc="send every Nth step (1 = every ΔT), 0 = stream off; above 1000: nack "
                "OUT_OF_RANGE with param_id 22 (stream_divider)",
            ),
            Field(
                "content",
                "u8",
                lo=1,
                hi=7,
                doc="StreamContent bits, at least one (also when the divider is 0); another "
                "value: nack OUT_OF_RANGE with param_id 23 (stream_content)",
            ),
        ),
        "Stream rate and content at once (same as setting stream_divider and stream_content).",
        replies=("ack", "nack"),
    ),
)


class ResetKind(enum.IntEnum):
    """``reset.kind``."""

    POSE = 0
    BIAS = 1
    DEFAULTS = 2
    REBOOT = 3


#: What each reset kind means (used by the specification and tools).
RESET_DOCS: Final[Mapping[ResetKind, str]] = {
    ResetKind.POSE: "pose and velocity to zero, heading to zero; bias kept",
    ResetKind.BIAS: "re-estimate the gyro bias (the robot must be still)",
    ResetKind.DEFAULTS: "load the default configuration into RAM (not saved)",
    ResetKind.REBOOT: "restart the firmware (ACK first, then boot, bias estimation, ready)",
}


class StreamContent(enum.IntFlag):
    """``set_stream.content`` and the ``stream_content`` parameter."""

    POSE = 1
    VELOCITY = 2
    RAW = 4


BY_NAME: Final[Mapping[str, Message]] = {m.name: m for m in MESSAGES}
BY_TYPE: Final[Mapping[int, Message]] = {m.type_id: m for m in MESSAGES}

#: Largest payload any version-1 frame may carry; a longer length byte is a false start.
MAX_PAYLOAD: Final = 64


def message(name: str) -> Message:
    """The message called ``name``; ``ValueError`` listing the valid names otherwise."""
    try:
        return BY_NAME[name]
    except KeyError:
        raise ValueError(f"unknown message {name!r}; valid: {', '.join(BY_NAME)}") from None


# --------------------------------------------------------------------------------------------
# Configuration parameters
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Param:
    """One configuration parameter: a raw ``int32`` on the wire and in flash.

    Attributes:
        id: parameter id in get_config / set_config.
        name: name used by the host API and ``opws config``.
        unit: unit of the scaled value ("" for counts, enums and flags).
        scale: scaled value = raw * scale (``None``: the raw integer is the value).
        lo, hi: accepted raw range, inclusive.
        default: raw default.
        doc: what it does.
        choices: names of the values of an enumerated parameter.
        at_boot: the new value takes effect at the next boot (save, then reset REBOOT), not now.
    """

    id: int
    name: str
    unit: str
    scale: float | None
    lo: int
    hi: int
    default: int
    doc: str
    choices: Mapping[int, str] | None = None
    at_boot: bool = False

    def range_text(self) -> str:
        if self.choices:
            return ", ".join(f"{v}={n}" for v, n in self.choices.items())
        if self.scale is None:
            return f"{self.lo}..{self.hi} {self.unit}".rstrip()
        return f"{self.lo * self.scale:.9g}..{self.hi * self.scale:.9g} {self.unit}".rstrip()

    def check_raw(self, raw: int) -> bool:
        """True if ``raw`` is an accepted value."""
        if not self.lo <= raw <= self.hi:
            return False
        return self.choices is None or raw in self.choices

    def to_raw(self, value: int | float | str) -> int:
        """Scaled value (or choice name) -> raw, refusing what is out of range.

        This is the one parser of a parameter's value, for every caller (``opws config set``,
        ``--set`` of ``opws simulate`` and ``opws serve``, the rig's factory overrides). Text
        is a choice name, or a number in the parameter's unit: a decimal, ``1e3`` or, for an
        integer parameter, ``0x100``; an integer parameter takes a number that is a whole
        integer (``1e3`` is 1000, ``1.5`` is refused).
        """
        given = value  # for the messages: what the caller wrote
        if isinstance(value, str):
            text = value.strip()
            if self.choices:
                for raw, name in self.choices.items():
                    if name == text:
                        return raw
            try:
                value = float(text) if self.scale is not None else int(text, 0)
            except ValueError:
                try:
                    value = float(text)  # an integer parameter given as 1e3 or 1000.0
                except ValueError:
                    raise ConfigError(
                        f"{self.name}: expected {self.range_text()}, got {given!r}"
                    ) from None
        number: int | float = value
        if isinstance(number, bool) or not isinstance(number, int | float):
            raise ConfigError(f"{self.name}: expected {self.range_text()}, got {given!r}")
        if self.scale is not None:
            if not math.isfinite(number):
                raise ConfigError(f"{self.name}: expected {self.range_text()}, got {given!r}")
            raw = math.floor(number / self.scale + 0.5)  # a tie upwards, as every encoder
        elif isinstance(number, float):
            if not number.is_integer():
                raise ConfigError(f"{self.name}: expected an integer, got {given!r}")
            raw = int(number)
        else:
            raw = number
        if not self.check_raw(raw):
            raise ConfigError(f"{self.name}: expected {self.range_text()}, got {given!r}")
        return raw

    def from_raw(self, raw: int) -> int | float | str:
        """Raw -> scaled value (choice name for enumerations)."""
        if self.choices and raw in self.choices:
            return self.choices[raw]
        return raw if self.scale is None else raw * self.scale


Q30: Final = 2.0**-30
_UM: Final = 1e-6

_G: Final = 1 << 30  # 1.0 in Q2.30

# fmt: off
PARAMS: Final[tuple[Param, ...]] = (
    #     id  name                  unit     scale  lo          hi          default
    Param(1,  "step_us",            "us",    None,  250,        20000,      1000,
          "dead-reckoning period ΔT", at_boot=True),
    Param(2,  "integration",        "",      None,  0,          2,          2,
          "integration of each step", choices={0: "euler", 1: "midpoint", 2: "exact"}),
    Param(3,  "encoder_mode",       "",      None,  0,          1,          1,
          "encoder input: EXTI edge interrupts or timer", choices={0: "exti", 1: "timer"},
          at_boot=True),
    Param(4,  "counts_per_rev_x",   "count", None,  16,         1 << 20,    4096,
          "X encoder counts per wheel turn (x4 decoding)"),
    Param(5,  "counts_per_rev_y",   "count", None,  16,         1 << 20,    4096,
          "Y encoder counts per wheel turn (x4 decoding)"),
    Param(6,  "wheel_diameter_x_m", "m",     _UM,   5000,       200000,     38000,
          "X wheel nominal diameter"),
    Param(7,  "wheel_diameter_y_m", "m",     _UM,   5000,       200000,     38000,
          "Y wheel nominal diameter"),
    Param(8,  "dir_x",              "",      None,  -1,         1,          1,
          "X encoder direction", choices={-1: "reversed", 1: "normal"}),
    Param(9,  "dir_y",              "",      None,  -1,         1,          1,
          "Y encoder direction", choices={-1: "reversed", 1: "normal"}),
    Param(10, "k_x",                "",      Q30,   _G // 2,    3 * _G // 2, _G,
          "X scale calibration (true distance / odometer distance), Q2.30"),
    Param(11, "k_y",                "",      Q30,   _G // 2,    3 * _G // 2, _G,
          "Y scale calibration (true distance / odometer distance), Q2.30"),
    Param(12, "alpha_rad",          "rad",   1e-6,  -100000,    100000,     0,
          "non-orthogonality: the Y wheel rolls at 90° + alpha from the X wheel (CCW +)"),
    Param(13, "x_wheel_offset_m",   "m",     _UM,   -1000000,   1000000,    0,
          "signed distance from the odometer origin to the X wheel's rolling line, + on +Y"),
    Param(14, "y_wheel_offset_m",   "m",     _UM,   -1000000,   1000000,    0,
          "signed distance from the odometer origin to the Y wheel's rolling line, + on +X"),
    Param(15, "centre_x_m",         "m",     _UM,   -2000000,   2000000,    0,
          "robot centre from the odometer origin, body X"),
    Param(16, "centre_y_m",         "m",     _UM,   -2000000,   2000000,    0,
          "robot centre from the odometer origin, body Y"),
    Param(17, "pose_point",         "",      None,  0,          1,          1,
          "point whose pose is reported", choices={0: "odometer", 1: "centre"}),
    Param(18, "gyro_scale",         "",      Q30,   966367642,  1181116006, _G,
          "gyro scale factor correction, Q2.30, 0.9..1.1"),
    Param(19, "gyro_bias_radps",    "rad/s", 1e-9,  -10000000,  10000000,   0,
          "gyro bias subtracted when bias_time_ms is 0"),
    Param(20, "bias_time_ms",       "ms",    None,  0,          60000,      2000,
          "start-up gyro bias estimation (robot still), 0 = use gyro_bias_radps"),
    Param(21, "gyro_timeout_ms",    "ms",    None,  2,          1000,       10,
          "silence after which the gyro is declared lost (FAULT)"),
    Param(22, "stream_divider",     "",      None,  0,          1000,       1,
          "stream every Nth step, 0 = stream off"),
    Param(23, "stream_content",     "",      None,  1,          7,          1,
          "StreamContent bits: 1 pose, 2 velocity, 4 raw"),
    Param(24, "can_base_id",        "",      None,  0,          0x7F0,      0x100,
          "first of the 16 CAN identifiers the device uses", at_boot=True),
    Param(25, "unit_yaw_rad",       "rad",   1e-6,  -3141592,   3141592,    0,
          "yaw of the wheel unit: rotation of the odometer frame into the body frame (CCW +)"),
)
# fmt: on

PARAMS_BY_ID: Final[Mapping[int, Param]] = {p.id: p for p in PARAMS}
PARAMS_BY_NAME: Final[Mapping[str, Param]] = {p.name: p for p in PARAMS}


def param(key: str | int) -> Param:
    """The parameter with this name or id; ``ConfigError`` listing the names otherwise."""
    found = PARAMS_BY_ID.get(key) if isinstance(key, int) else PARAMS_BY_NAME.get(key)
    if found is None:
        raise ConfigError(f"unknown parameter {key!r}; valid: {', '.join(PARAMS_BY_NAME)}")
    return found
