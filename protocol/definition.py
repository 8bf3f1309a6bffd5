"""The machine-readable definition of the protocol (``definition.json``), from the catalogue.

For implementers in other languages: every serial message and CAN frame with its fields
(offset, wire type, unit, scale, range, whether it wraps), the status word, the error codes,
reset kinds and stream content bits, every configuration parameter, and the framing and CRC
constants. ``opws protocol-files`` writes it and ``opws protocol-files --check`` (run by CI)
fails when it is stale. The prose, the rules a decoder follows, is ``PROTOCOL.md``.

Numbers are JSON numbers: a scale is the float the SI value is ``raw × scale`` of (binary
angles: 2π/2³², also given as ``scale_text``); ``min`` and ``max`` are raw integers.
"""

from __future__ import annotations

import math
from typing import Any, Final

from protocol.can import (
    CAN_MESSAGES,
    DEFAULT_BASE_ID,
    ID_SPAN,
    MAX_BASE_ID,
    RESERVED_OFFSETS,
    SYNC_EVERY_POSES,
    SYNC_EVERY_US,
)
from protocol.catalogue import (
    ERROR_DOCS,
    FLAG_DOCS,
    MAX_PAYLOAD,
    MESSAGES,
    PARAMS,
    PROTOCOL_MAJOR,
    PROTOCOL_MINOR,
    RESET_DOCS,
    STATE_MASK,
    STATUS_RESERVED_MASK,
    DeviceState,
    StreamContent,
)
from protocol.fields import Field
from protocol.framing import CRC_SIZE, HEADER_SIZE, SYNC

#: Bumped when the layout of this file changes (not the protocol's version).
SCHEMA_VERSION: Final = 1


def _scale_text(f: Field) -> str | None:
    if f.scale is None:
        return None
    if f.unit == "rad" and f.bits == 32 and math.isclose(f.scale, 2 * math.pi / 2**32):
        return "2*pi/2^32"
    return None


def _fields(fields: tuple[Field, ...], first_offset: int) -> list[dict[str, Any]]:
    out = []
    offset = first_offset
    for f in fields:
        entry: dict[str, Any] = {
            "name": f.name,
            "offset": offset,
            "type": f.kind,
            "size": f.size,
            "signed": f.signed,
            "unit": f.unit,
            "scale": f.scale,
            "min": f.raw_min,
            "max": f.raw_max,
            "wraps": f.wrap,
            "doc": f.doc,
        }
        text = _scale_text(f)
        if text is not None:
            entry["scale_text"] = text
        out.append(entry)
        offset += f.size
    return out


def definition() -> dict[str, Any]:
    """The whole definition as a JSON-ready dict."""
    return {
        "schema_version": SCHEMA_VERSION,
        "protocol": {"name": "opws", "major": PROTOCOL_MAJOR, "minor": PROTOCOL_MINOR},
        "conventions": {
            "byte_order": "little-endian, two's complement",
            "si_value": "raw * scale",
            "rounding": "floor(value / scale + 1/2): to nearest, a tie upwards",
            "device_out_of_range": "clamped to the field's limit, status bit VALUE_CLAMPED",
            "binary_angle": "int32, 2^32 per turn: raw * 2*pi/2^32 rad in [-pi, pi)",
        },
        "serial": {
            "sync": SYNC.hex(),
            "header": [
                {"offset": 0, "size": 2, "name": "sync"},
                {"offset": 2, "size": 1, "name": "version", "value": PROTOCOL_MAJOR},
                {"offset": 3, "size": 1, "name": "length", "max": MAX_PAYLOAD},
                {"offset": 4, "size": 1, "name": "type"},
                {"offset": 5, "size": 1, "name": "seq"},
            ],
            "header_size": HEADER_SIZE,
            "crc_size": CRC_SIZE,
            "max_payload": MAX_PAYLOAD,
            "crc": {
                "name": "CRC-32/ISO-HDLC",
                "width": 32,
                "poly": "0x04C11DB7",
                "init": "0xFFFFFFFF",
                "refin": True,
                "refout": True,
                "xorout": "0xFFFFFFFF",
                "check": "0xCBF43926",
                "covers": "bytes 0 .. 5 + length (sync, header, payload)",
                "byte_order": "little-endian",
            },
        },
        "messages": [
            {
                "name": m.name,
                "type_id": m.type_id,
                "direction": m.direction,
                "size": m.size,
                "replies": list(m.replies),
                "doc": m.doc,
                "fields": _fields(m.fields, HEADER_SIZE),
            }
            for m in MESSAGES
        ],
        "status": {
            "state": {
                "mask": STATE_MASK,
                "values": {str(s.value): s.name for s in DeviceState},
            },
            "flags": [
                {"name": f.name, "bit": f.value.bit_length() - 1, "doc": doc}
                for f, doc in FLAG_DOCS.items()
            ],
            "reserved_mask": STATUS_RESERVED_MASK,
        },
        "error_codes": [{"code": e.value, "name": e.name, "doc": d} for e, d in ERROR_DOCS.items()],
        "reset_kinds": [{"kind": k.value, "name": k.name, "doc": d} for k, d in RESET_DOCS.items()],
        "stream_content": [{"bit": c.value, "name": (c.name or "").lower()} for c in StreamContent],
        "parameters": [
            {
                "id": p.id,
                "name": p.name,
                "unit": p.unit,
                "scale": p.scale,
                "min": p.lo,
                "max": p.hi,
                "default": p.default,
                "choices": None if p.choices is None else {str(k): v for k, v in p.choices.items()},
                "takes_effect": "boot" if p.at_boot else "now",
                "doc": p.doc,
            }
            for p in PARAMS
        ],
        "can": {
            "identifiers": "11-bit, base + offset",
            "default_base": DEFAULT_BASE_ID,
            "max_base": MAX_BASE_ID,
            "id_span": ID_SPAN,
            "reserved_offsets": list(RESERVED_OFFSETS),
            "pose_sync": {"every_poses": SYNC_EVERY_POSES, "every_us": SYNC_EVERY_US},
            "frames": [
                {
                    "name": m.name,
                    "offset": m.offset,
                    "content": m.content,
                    "dlc": None if m.content == "tunnel" else m.dlc,
                    "dlc_range": [1, 8] if m.content == "tunnel" else [m.dlc, m.dlc],
                    "every": m.every,
                    "doc": m.doc,
                    "fields": _fields(m.fields, 0),
                }
                for m in CAN_MESSAGES
            ],
        },
    }
