"""Integer field types of the wire protocol and their scaled (SI) conversion.

A field is an integer on the wire (little-endian). When it has a ``scale`` its SI value is
``raw * scale``; encoding rounds ``value / scale`` to the nearest integer, a tie upwards
(``floor(value / scale + 1/2)``, the device's rule: PROTOCOL.md §1). A field marked ``wrap``
(binary angles, free-running counters) is reduced modulo 2**bits instead of being refused; every
other field refuses a value outside its range with a :class:`~protocol.errors.FieldRangeError`
that names the field, the range and the value (the device clamps instead, and says so in the
status word).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final

from protocol.errors import FieldRangeError

#: Field kind -> (bits, signed). 24-bit kinds appear only in CAN frames.
KINDS: Final[dict[str, tuple[int, bool]]] = {
    "u8": (8, False),
    "u16": (16, False),
    "u24": (24, False),
    "u32": (32, False),
    "u64": (64, False),
    "i8": (8, True),
    "i16": (16, True),
    "i24": (24, True),
    "i32": (32, True),
    "i64": (64, True),
}

#: struct format character of each kind that struct can pack directly.
STRUCT_CODES: Final[dict[str, str]] = {
    "u8": "B",
    "u16": "H",
    "u32": "I",
    "u64": "Q",
    "i8": "b",
    "i16": "h",
    "i32": "i",
    "i64": "q",
}

#: Scale of a 32-bit binary angle: 2**32 counts per turn, in rad per count.
BINARY_ANGLE_32_RAD: Final = 2.0 * math.pi / 2.0**32

Number = int | float


@dataclass(frozen=True)
class Field:
    """One integer field of a message or CAN frame.

    Attributes:
        name: field name, with its unit as suffix where it has one (``x_m``, ``t_us``).
        kind: wire type, one of :data:`KINDS`.
        unit: unit of the SI value (after scaling), "" for pure numbers and bit fields.
        scale: SI value per raw count; ``None`` means the raw integer is the value.
        wrap: reduce out-of-range values modulo 2**bits (binary angles, counters).
        doc: one line for the specification.
        lo, hi: narrower raw range than the kind allows (``None``: the kind's range).
    """

    name: str
    kind: str
    unit: str = ""
    scale: float | None = None
    wrap: bool = False
    doc: str = ""
    lo: int | None = None
    hi: int | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"field {self.name}: unknown kind {self.kind!r}")

    @property
    def bits(self) -> int:
        return KINDS[self.kind][0]

    @property
    def signed(self) -> bool:
        return KINDS[self.kind][1]

    @property
    def size(self) -> int:
        """Size on the wire in bytes."""
        return self.bits // 8

    @property
    def raw_min(self) -> int:
        if self.lo is not None:
            return self.lo
        return -(1 << (self.bits - 1)) if self.signed else 0

    @property
    def raw_max(self) -> int:
        if self.hi is not None:
            return self.hi
        return (1 << (self.bits - 1)) - 1 if self.signed else (1 << self.bits) - 1

    def range_text(self) -> str:
        """The accepted range in the units of the value, e.g. ``-2147.483648..2147.483647 m``."""
        if self.scale is None:
            text = f"{self.raw_min}..{self.raw_max}"
        else:
            text = f"{self.raw_min * self.scale:.12g}..{self.raw_max * self.scale:.12g}"
        return f"{text} {self.unit}".rstrip()

    def to_raw(self, value: object, where: str = "") -> int:
        """Convert a value (SI when scaled) to its raw integer, refusing what does not fit.

        Args:
            value: the value; an int for unscaled fields, any finite real for scaled ones
                (anything else is refused here, so the type is checked at run time).
            where: prefix for error messages (the message name).

        Raises:
            FieldRangeError: the value is not finite, not an integer where one is needed,
                or outside the field's range (for fields that do not wrap).
        """
        label = f"{where}.{self.name}" if where else self.name
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise FieldRangeError(f"{label}: expected a number, got {value!r}")
        if self.scale is None:
            if isinstance(value, float):
                if not value.is_integer():
                    raise FieldRangeError(f"{label}: expected an integer, got {value!r}")
                value = int(value)
            raw = value
        else:
            if not math.isfinite(value):
                raise FieldRangeError(f"{label}: expected {self.range_text()}, got {value!r}")
            raw = math.floor(value / self.scale + 0.5)
        if self.wrap:
            span = 1 << self.bits
            raw %= span
            if self.signed and raw >= span >> 1:
                raw -= span
            return int(raw)
        if not self.raw_min <= raw <= self.raw_max:
            raise FieldRangeError(f"{label}: expected {self.range_text()}, got {value!r}")
        return int(raw)

    def check_raw(self, raw: object, where: str = "") -> int:
        """Check a raw integer against the field's range (wrapping where the field wraps)."""
        label = f"{where}.{self.name}" if where else self.name
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise FieldRangeError(f"{label}: expected a raw integer, got {raw!r}")
        if self.wrap:
            span = 1 << self.bits
            raw %= span
            if self.signed and raw >= span >> 1:
                raw -= span
            return raw
        if not self.raw_min <= raw <= self.raw_max:
            raise FieldRangeError(
                f"{label}: expected raw {self.raw_min}..{self.raw_max}, got {raw!r}"
            )
        return raw

    def from_raw(self, raw: int) -> Number:
        """The value of a raw integer: SI float when scaled, else the integer itself."""
        return raw if self.scale is None else raw * self.scale


def raw_values(
    fields: Sequence[Field], values: Mapping[str, Any], scaled: bool, where: str
) -> list[int]:
    """Each field's raw integer, in field order, from ``values`` (SI when ``scaled``, else raw
    integers; every field's name must be there).

    The values are taken as ``Any``: each field checks its value's type itself and refuses a
    wrong one with :class:`FieldRangeError` (a narrower annotation would make the compiled
    build raise its own TypeError at the call instead).
    """
    if scaled:
        return [f.to_raw(values[f.name], where) for f in fields]
    return [f.check_raw(int(values[f.name]), where) for f in fields]
