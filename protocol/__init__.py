"""opws wire protocol: message catalogue, serial framing, CAN mapping. Pure: no I/O.

The specification is ``protocol/PROTOCOL.md``; everything here is derived from
:mod:`protocol.catalogue`.

Example:
    >>> from protocol import encode, StreamDecoder
    >>> frame = encode("ping", {"token": 7}, seq=1)
    >>> StreamDecoder().feed(frame)[0].fields
    {'token': 7}
"""

# First: with OPWS_PURE_PYTHON=1 the modules below are imported from their source.
from protocol import _native  # noqa: F401
from protocol.can import (
    CAN_BY_NAME,
    CAN_MESSAGES,
    DEFAULT_BASE_ID,
    CanFrameDecoded,
    CanMessage,
    JoinedPose,
    PoseJoiner,
    decode_can,
    encode_can,
    pose_to_can,
    tunnel_chunks,
)
from protocol.catalogue import (
    BY_NAME,
    BY_TYPE,
    MAX_PAYLOAD,
    MESSAGES,
    PARAMS,
    PARAMS_BY_ID,
    PARAMS_BY_NAME,
    PROTOCOL_MAJOR,
    PROTOCOL_MINOR,
    DeviceState,
    ErrorCode,
    Message,
    Param,
    ResetKind,
    StatusFlag,
    StreamContent,
    message,
    param,
    status_text,
)
from protocol.errors import (
    ConfigError,
    CrcError,
    FieldRangeError,
    FrameError,
    OpwsError,
    ProtocolError,
)
from protocol.fields import BINARY_ANGLE_32_RAD, Field
from protocol.framing import (
    MAX_FRAME,
    OVERHEAD,
    SYNC,
    DecoderStats,
    Frame,
    StreamDecoder,
    crc32,
    decode,
    encode,
    encode_raw_payload,
)

__all__ = [
    "BINARY_ANGLE_32_RAD",
    "BY_NAME",
    "BY_TYPE",
    "CAN_BY_NAME",
    "CAN_MESSAGES",
    "DEFAULT_BASE_ID",
    "MAX_FRAME",
    "MAX_PAYLOAD",
    "MESSAGES",
    "OVERHEAD",
    "PARAMS",
    "PARAMS_BY_ID",
    "PARAMS_BY_NAME",
    "PROTOCOL_MAJOR",
    "PROTOCOL_MINOR",
    "SYNC",
    "CanFrameDecoded",
    "CanMessage",
    "ConfigError",
    "CrcError",
    "DecoderStats",
    "DeviceState",
    "ErrorCode",
    "Field",
    "FieldRangeError",
    "Frame",
    "FrameError",
    "JoinedPose",
    "Message",
    "OpwsError",
    "Param",
    "PoseJoiner",
    "ProtocolError",
    "ResetKind",
    "StatusFlag",
    "StreamContent",
    "StreamDecoder",
    "crc32",
    "decode",
    "decode_can",
    "encode",
    "encode_can",
    "encode_raw_payload",
    "message",
    "param",
    "pose_to_can",
    "status_text",
    "tunnel_chunks",
]
