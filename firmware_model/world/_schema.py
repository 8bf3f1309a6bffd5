"""A small schema language for the scenario, profile and hardware data files.

Each field is declared with its type, range, unit and default; :func:`validate` refuses a
missing, unknown or out-of-range field with a one-line :class:`WorldConfigError` naming the
field (dotted path) and the allowed range, and returns a plain dict with defaults filled in.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Union

from firmware_model.world._errors import WorldConfigError

#: Marker default of a field that must be given.
REQUIRED: Any = object()


@dataclass(frozen=True)
class Num:
    """A number in ``lo..hi`` (inclusive) with a unit; ``integer`` refuses fractions."""

    lo: float
    hi: float
    default: Any = REQUIRED
    unit: str = ""
    integer: bool = False
    doc: str = ""

    def text(self) -> str:
        if self.integer:
            return f"{int(self.lo)}..{int(self.hi)} {self.unit}".rstrip()
        return f"{self.lo:g}..{self.hi:g} {self.unit}".rstrip()


@dataclass(frozen=True)
class Choice:
    """One of a fixed set of values (strings or integers)."""

    values: tuple[Any, ...]
    default: Any = REQUIRED
    doc: str = ""

    def text(self) -> str:
        return "|".join(str(v).lower() if isinstance(v, bool) else str(v) for v in self.values)


@dataclass(frozen=True)
class Text:
    """Free text (names, descriptions)."""

    default: Any = REQUIRED
    max_len: int = 200
    doc: str = ""

    def text(self) -> str:
        return f"a string of at most {self.max_len} characters"


@dataclass(frozen=True)
class Pair:
    """Two numbers ``[a, b]``, each in ``lo..hi``."""

    lo: float
    hi: float
    default: Any = REQUIRED
    unit: str = ""
    doc: str = ""

    def text(self) -> str:
        return f"[a, b] with a, b in {self.lo:g}..{self.hi:g} {self.unit}".rstrip()


@dataclass(frozen=True)
class Table:
    """A nested table of named fields; ``default`` None makes the whole table optional."""

    fields: Mapping[str, Spec]
    default: Any = field(default_factory=dict)
    doc: str = ""

    def text(self) -> str:
        return "a table with fields " + ", ".join(self.fields)


@dataclass(frozen=True)
class Tagged:
    """An array of tables, each chosen by its ``tag`` field among ``variants``."""

    tag: str
    variants: Mapping[str, Table]
    default: Any = field(default_factory=list)
    max_items: int = 1000
    doc: str = ""

    def text(self) -> str:
        return f"an array of tables with {self.tag} = " + "|".join(self.variants)


Spec = Union[Num, Choice, Text, Pair, Table, Tagged]  # noqa: UP007 (recursive alias)


def _fail(source: str, path: str, message: str) -> WorldConfigError:
    return WorldConfigError(f"{source}: {path}: {message}")


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check_num(spec: Num, value: Any, source: str, path: str) -> float | int:
    if not _is_number(value) or not math.isfinite(value):
        raise _fail(source, path, f"expected {spec.text()}, got {value!r}")
    if spec.integer:
        if isinstance(value, float) and not value.is_integer():
            raise _fail(source, path, f"expected an integer in {spec.text()}, got {value!r}")
        value = int(value)
    if not spec.lo <= value <= spec.hi:
        raise _fail(source, path, f"expected {spec.text()}, got {value!r}")
    return value if spec.integer else float(value)


def _check(spec: Spec, value: Any, source: str, path: str) -> Any:
    if isinstance(spec, Num):
        return _check_num(spec, value, source, path)
    if isinstance(spec, Choice):
        if not any(type(v) is type(value) and v == value for v in spec.values):
            raise _fail(source, path, f"expected {spec.text()}, got {value!r}")
        return value
    if isinstance(spec, Text):
        if not isinstance(value, str) or len(value) > spec.max_len:
            raise _fail(source, path, f"expected {spec.text()}, got {value!r}")
        return value
    if isinstance(spec, Pair):
        if not isinstance(value, list | tuple) or len(value) != 2:
            raise _fail(source, path, f"expected {spec.text()}, got {value!r}")
        one = Num(spec.lo, spec.hi, unit=spec.unit)
        return tuple(_check_num(one, v, source, path) for v in value)
    if isinstance(spec, Table):
        if not isinstance(value, Mapping):
            raise _fail(source, path, f"expected {spec.text()}, got {value!r}")
        return validate(value, spec, source, path)
    if isinstance(spec, Tagged):
        if not isinstance(value, list | tuple) or len(value) > spec.max_items:
            raise _fail(source, path, f"expected {spec.text()} (at most {spec.max_items})")
        items = []
        for i, item in enumerate(value):
            where = f"{path}[{i}]"
            if not isinstance(item, Mapping):
                raise _fail(source, where, f"expected a table, got {item!r}")
            kind = item.get(spec.tag, REQUIRED)
            if kind is REQUIRED:
                raise _fail(
                    source,
                    f"{where}.{spec.tag}",
                    "missing field (expected " + "|".join(spec.variants) + ")",
                )
            if kind not in spec.variants:
                raise _fail(
                    source,
                    f"{where}.{spec.tag}",
                    "expected " + "|".join(spec.variants) + f", got {kind!r}",
                )
            rest = {k: v for k, v in item.items() if k != spec.tag}
            checked = validate(rest, spec.variants[kind], source, where)
            checked[spec.tag] = kind
            items.append(checked)
        return items
    raise TypeError(f"unknown spec {spec!r}")  # pragma: no cover


def validate(data: Mapping[str, Any], spec: Table, source: str, prefix: str = "") -> dict[str, Any]:
    """Check ``data`` against ``spec`` and return it with defaults filled in.

    Args:
        data: the parsed table (from TOML or JSON).
        spec: the schema of the table.
        source: what is being read, for messages (e.g. ``scenario straight-x``).
        prefix: dotted path of this table inside the document.

    Raises:
        WorldConfigError: one line naming the first bad field and what is allowed.
    """
    out: dict[str, Any] = {}
    for key in data:
        if key not in spec.fields:
            path = f"{prefix}.{key}" if prefix else str(key)
            allowed = ", ".join(spec.fields) or "none"
            raise _fail(source, path, f"unknown field (allowed here: {allowed})")
    for key, sub in spec.fields.items():
        path = f"{prefix}.{key}" if prefix else key
        if key in data:
            out[key] = _check(sub, data[key], source, path)
        elif sub.default is REQUIRED:
            raise _fail(source, path, f"missing field (expected {sub.text()})")
        elif isinstance(sub, Table) and isinstance(sub.default, dict):
            out[key] = validate(sub.default, sub, source, path)
        else:
            out[key] = sub.default
    return out


def describe(spec: Table, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """Rows (field path, allowed, default, doc) of a schema, for the documentation."""
    rows: list[tuple[str, str, str, str]] = []
    for key, sub in spec.fields.items():
        path = f"{prefix}.{key}" if prefix else key
        if isinstance(sub, Table):
            rows += describe(sub, path)
        elif isinstance(sub, Tagged):
            for name, variant in sub.variants.items():
                rows += describe(variant, f"{path}[{sub.tag}={name}]")
        else:
            if sub.default is REQUIRED:
                default = "required"
            elif sub.default is None:
                default = "-"
            elif isinstance(sub.default, bool):
                default = str(sub.default).lower()
            else:
                default = repr(sub.default)
            rows.append((path, sub.text(), default, sub.doc))
    return rows
