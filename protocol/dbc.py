"""Generate ``opws.dbc`` (the CAN database that cantools and CAN tools load) from the catalogue.

Signals are little-endian (Intel, ``@1``) at the byte offsets of :mod:`protocol.can`, scaled
to SI with the same factor our decoder multiplies by, so a DBC tool decodes every frame to the
same numbers. The tunnel identifiers carry a byte stream, not signals, and are described only
in a comment.
"""

from __future__ import annotations

from protocol.can import CAN_MESSAGES, DEFAULT_BASE_ID, check_base
from protocol.catalogue import PROTOCOL_MAJOR, PROTOCOL_MINOR
from protocol.fields import Field

_DEVICE = "OPWS"
_HOST = "HOST"


def _number(value: float | int) -> str:
    """Shortest text that reads back as the same float (or an exact integer)."""
    if isinstance(value, int) or (float(value).is_integer() and abs(value) < 2**53):
        return str(int(value))
    return repr(float(value))


def _signal(f: Field, start_bit: int) -> str:
    scale = 1 if f.scale is None else f.scale
    lo, hi = f.raw_min * scale, f.raw_max * scale
    sign = "-" if f.signed else "+"
    return (
        f" SG_ {f.name} : {start_bit}|{f.bits}@1{sign} ({_number(scale)},0) "
        f'[{_number(lo)}|{_number(hi)}] "{f.unit}" {_HOST}'
    )


def dbc_text(base: int = DEFAULT_BASE_ID) -> str:
    """The DBC file for a device whose ``can_base_id`` is ``base``."""
    check_base(base)
    lines = [
        'VERSION ""',
        "",
        "NS_ :",
        "",
        "BS_:",
        "",
        f"BU_: {_DEVICE} {_HOST}",
        "",
    ]
    tunnels = " ".join(
        f"0x{m.can_id(base):03X} {m.name}: {m.doc}" for m in CAN_MESSAGES if m.content == "tunnel"
    )
    comments = [
        f'CM_ "opws positioning board, protocol {PROTOCOL_MAJOR}.{PROTOCOL_MINOR}, '
        f"base identifier 0x{base:03X}. Generated from protocol/catalogue.py and "
        f"protocol/can.py; see protocol/PROTOCOL.md. Tunnel identifiers (no signals: "
        f'concatenate their data bytes and decode them as serial frames): {tunnels}";'
    ]
    for msg in CAN_MESSAGES:
        can_id = msg.can_id(base)
        if msg.content == "tunnel":
            continue
        lines.append(f"BO_ {can_id} {msg.name.upper()}: {msg.dlc} {_DEVICE}")
        bit = 0
        for f in msg.fields:
            lines.append(_signal(f, bit))
            if f.doc:
                comments.append(f'CM_ SG_ {can_id} {f.name} "{f.doc}";')
            bit += f.bits
        lines.append("")
        comments.append(f'CM_ BO_ {can_id} "{msg.doc}";')
    return "\n".join(lines + comments) + "\n"
