"""TUM trajectory rows written with numpy: the bytes of ``f"{v:.{d}f}"`` without a Python
format call per number.

At 10 kHz truth, formatting row by row costs about 25 ms per simulated second, more than the
rest of ``opws simulate`` may spend. Here each column is rounded to an integer count of
``10**-d`` (exactly as ``%.{d}f`` rounds: a value within the product's rounding error of a
tie, or not finite, is formatted by Python instead), its digits are laid out in a byte
matrix, and the unused leading positions are squeezed out in one pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

#: Values whose count of 10**-decimals reaches this are formatted by Python: below it the
#: count and its base-1000 digits are exact in float64 arithmetic (floor of a correctly
#: rounded quotient), which numpy does far faster than int64 division.
_EXACT_LIMIT = 2.0e15


def fixed_columns(items: list[tuple[F64, int] | bytes]) -> bytes:
    """Rows made of ``items``: ``(values, decimals)`` columns and literal ``bytes`` between
    them (separators, constant fields, the line end), in order.

    Every number reads as ``f"{value:.{decimals}f}"`` prints it (``-0.0`` keeps its sign).
    """
    n = next(len(item[0]) for item in items if not isinstance(item, bytes))
    if n == 0:
        return b""
    widths = [_literal(item).size if isinstance(item, bytes) else _words(item[1]) for item in items]
    out = np.zeros((n, sum(widths)), np.uint32)
    at = 0
    late: list[tuple[int, int, F64, int, npt.NDArray[np.intp]]] = []
    for item, width in zip(items, widths, strict=True):
        if isinstance(item, bytes):
            out[:, at : at + width] = _literal(item)
        else:
            values = np.asarray(item[0], np.float64)
            rows = _number_words(values, item[1], out[:, at : at + width])
            if rows.size:
                late.append((at, width, values, item[1], rows))
        at += width
    flat = out.view(np.uint8).ravel()
    if not late:
        return flat[flat != 0].tobytes()
    # Values left to Python (near a tie, huge, not finite) replace their cells row by row.
    lines = flat.reshape(n, -1)
    blob = lines.tobytes()
    row_bytes = lines.shape[1]
    texts: dict[int, dict[int, bytes]] = {}
    for at, _w, values, decimals, rows in late:
        for i, x in zip(rows.tolist(), values[rows].tolist(), strict=True):
            texts.setdefault(i, {})[at] = f"{x:.{decimals}f}".encode()
    pieces: list[bytes] = []
    done = 0
    spans = {at: w for at, w, _v, _d, _r in late}
    for i in sorted(texts):
        pieces.append(_squeeze(blob[done * row_bytes : i * row_bytes]))
        row = blob[i * row_bytes : (i + 1) * row_bytes]
        cut = 0
        for at in sorted(texts[i]):
            pieces.append(_squeeze(row[cut : 4 * at]))
            pieces.append(texts[i][at])
            cut = 4 * (at + spans[at])
        pieces.append(_squeeze(row[cut:]))
        done = i + 1
    pieces.append(_squeeze(blob[done * row_bytes :]))
    return b"".join(pieces)


def _squeeze(data: bytes) -> bytes:
    return data.replace(b"\0", b"")


def tum_rows(t_s: F64, x_m: F64, y_m: F64, heading_rad: F64) -> bytes:
    """TUM rows ``t x y 0 0 0 qz qw`` (t to the microsecond, the rest to 1e-9)."""
    return fixed_columns(
        [
            (t_s, 6),
            b" ",
            (x_m, 9),
            b" ",
            (y_m, 9),
            b" 0 0 0 ",
            (np.sin(heading_rad / 2), 9),
            b" ",
            (np.cos(heading_rad / 2), 9),
            b"\n",
        ]
    )


@dataclass(frozen=True)
class TumRows:
    """TUM rows already formatted (:func:`tum_rows`), cut by row.

    Attributes:
        data: the rows' bytes.
        ends: the byte offset in ``data`` just past each row's line end.
    """

    data: bytes
    ends: I64

    @classmethod
    def of(cls, t_s: F64, x_m: F64, y_m: F64, heading_rad: F64) -> TumRows:
        """:func:`tum_rows` of the columns, with the end of every row."""
        data = tum_rows(t_s, x_m, y_m, heading_rad)
        ends = np.flatnonzero(np.frombuffer(data, np.uint8) == 10) + 1
        return cls(data, ends.astype(np.int64))

    def select(self, a: int, b: int) -> TumRows:
        """Rows ``a .. b-1``."""
        if a >= b:
            return TumRows(b"", self.ends[:0])
        lo = int(self.ends[a - 1]) if a else 0
        ends = self.ends[a:b]
        return TumRows(self.data[lo : int(ends[-1])], ends - lo if lo else ends)

    @classmethod
    def concatenate(cls, parts: list[TumRows]) -> TumRows:
        """The rows of ``parts`` one after the other."""
        if len(parts) == 1:
            return parts[0]
        shift = np.cumsum([0] + [len(p.data) for p in parts[:-1]])
        ends = np.concatenate([p.ends + s for p, s in zip(parts, shift.tolist(), strict=True)])
        return cls(b"".join(p.data for p in parts), ends.astype(np.int64))

    def __len__(self) -> int:
        return int(self.ends.size)


def _literal(text: bytes) -> npt.NDArray[np.uint32]:
    """``text`` as little-endian words, NUL padded (NULs are squeezed out of the rows)."""
    if b"\0" in text:
        raise ValueError("a literal of a row cannot hold NUL bytes")
    return np.frombuffer(text.ljust(-(-len(text) // 4) * 4, b"\0"), "<u4")


def _int_sizes(decimals: int) -> list[int]:
    """Digit groups of the integer part below the exact limit, most significant first."""
    digits = len(str(int(_EXACT_LIMIT) // 10**decimals))
    return ([digits % 3] if digits % 3 else []) + [3] * (digits // 3)


def _frac_sizes(decimals: int) -> list[int]:
    return [3] * (decimals // 3) + ([decimals % 3] if decimals % 3 else [])


def _words(decimals: int) -> int:
    """Words of one number: sign, integer groups, and the point with the decimal groups."""
    return 1 + len(_int_sizes(decimals)) + (1 + len(_frac_sizes(decimals)) if decimals else 0)


def _digit_table(width: int, zeros: bool) -> npt.NDArray[np.uint32]:
    """ASCII of 0 .. 10**width - 1 in one little-endian word each (NUL padded), with leading
    zeros or without."""
    words = [
        (f"{k:0{width}d}" if zeros else str(k)).encode().ljust(4, b"\0") for k in range(10**width)
    ]
    return np.frombuffer(b"".join(words), "<u4").copy()


_FULL = {w: _digit_table(w, True) for w in (1, 2, 3)}
_BARE = _digit_table(3, False)
_DOT = np.uint32(46)
_MINUS = np.uint32(45)


def _number_words(v: F64, decimals: int, out: npt.NDArray[np.uint32]) -> npt.NDArray[np.intp]:
    """Write ``v`` formatted with ``decimals`` decimals into the word columns ``out`` (NUL
    padded); return the rows left to Python (their cells are left blank)."""
    if not 0 <= decimals <= 12:
        raise ValueError(f"decimals: expected 0..12, got {decimals}")
    with np.errstate(invalid="ignore", over="ignore"):
        p = v * 10.0**decimals  # 10**decimals is exact in float64
        # %.{d}f rounds the exact binary value half to even; rint(p) equals that unless p lies
        # within its own rounding error of a tie.
        frac = np.abs(p - np.trunc(p))
        odd = np.abs(frac - 0.5) <= np.abs(p) * 2.3e-16 + 1e-300
        odd |= ~(np.abs(p) < _EXACT_LIMIT)  # huge, infinite or NaN
        a = np.abs(np.rint(p))
    rows = np.flatnonzero(odd)
    if rows.size:
        a[rows] = 0.0
    unit = float(10**decimals)
    ip = np.floor(a / unit)
    fp = a - ip * unit
    sizes = _int_sizes(decimals)
    np.copyto(out[:, 0], _MINUS, where=np.signbit(v))  # "-" for any negative, -0.0 too
    below = sum(sizes)
    x = ip
    groups: list[F64] = []
    for size in reversed(sizes):
        q = np.floor(x / 10.0**size)
        groups.append(x - q * 10.0**size)
        x = q
    groups.reverse()
    for j, (group, size) in enumerate(zip(groups, sizes, strict=True)):
        below -= size
        g = group.astype(np.intp)
        if below == 0:  # the units group: always printed
            out[:, 1 + j] = np.where(ip >= 10.0**size, _FULL[size][g], _BARE[g])
        else:
            word = np.where(ip >= 10.0 ** (below + size), _FULL[size][g], _BARE[g])
            out[:, 1 + j] = np.where(ip >= 10.0**below, word, 0)
    if decimals:
        k = 1 + len(sizes)
        out[:, k] = _DOT
        f_sizes = _frac_sizes(decimals)
        x = fp
        col = k + len(f_sizes)
        for size in reversed(f_sizes):
            q = np.floor(x / 10.0**size)
            out[:, col] = _FULL[size][(x - q * 10.0**size).astype(np.intp)]
            x = q
            col -= 1
    if rows.size:
        out[rows] = 0
    return rows
