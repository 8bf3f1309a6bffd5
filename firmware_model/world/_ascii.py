"""Vectorised text formatting of numeric columns (CSV and TUM rows without a per-row loop).

Each column becomes a right-aligned block of ASCII digits plus a mask of the characters that
belong to the value; the blocks of a row are joined and the masked characters are taken in row
order, so every row is formatted by a few numpy operations over the whole column.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

U8 = npt.NDArray[np.uint8]
Block = tuple[U8, npt.NDArray[np.bool_]]


def _digits(values: npt.NDArray[np.int64], width: int | None = None) -> Block:
    """Decimal digits of non-negative integers; ``width`` fixes a zero-padded width."""
    v = values.astype(np.int64)
    top = int(v.max()) if v.size else 0
    w = width if width is not None else max(1, len(str(top)))
    powers = 10 ** np.arange(w - 1, -1, -1, dtype=np.int64)
    mat = ((v[:, None] // powers[None, :]) % 10 + 48).astype(np.uint8)
    if width is not None:
        return mat, np.ones(mat.shape, dtype=bool)
    ndig = np.ones(v.shape, dtype=np.int64)
    for d in range(1, w):
        ndig += v >= 10**d
    mask = np.arange(w)[None, :] >= (w - ndig)[:, None]
    return mat, mask


def integer(values: npt.NDArray[np.integer]) -> Block:
    """A column of integers (either sign)."""
    v = values.astype(np.int64)
    neg = v < 0
    mat, mask = _digits(np.abs(v))
    sign = np.full((v.size, 1), ord("-"), dtype=np.uint8)
    return np.hstack((sign, mat)), np.hstack((neg[:, None], mask))


def fixed(values: npt.NDArray[np.float64], decimals: int) -> Block:
    """A column of reals with a fixed number of decimals (rounded half to even)."""
    scale = 10**decimals
    s = np.rint(values * scale).astype(np.int64)
    neg = s < 0
    a = np.abs(s)
    ip, ipm = _digits(a // scale)
    fp, fpm = _digits(a % scale, decimals)
    n = values.size
    sign = np.full((n, 1), ord("-"), dtype=np.uint8)
    dot = np.full((n, 1), ord("."), dtype=np.uint8)
    return (
        np.hstack((sign, ip, dot, fp)),
        np.hstack((neg[:, None], ipm, np.ones((n, 1), bool), fpm)),
    )


def literal(text: str, n: int) -> Block:
    """The same text on every row."""
    raw = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
    return np.tile(raw, (n, 1)), np.ones((n, raw.size), dtype=bool)


def lookup(index: npt.NDArray[np.integer], texts: list[str]) -> Block:
    """Per row, one of ``texts`` (all of the same length) chosen by ``index``."""
    table = np.array([list(t.encode("ascii")) for t in texts], dtype=np.uint8)
    mat = table[index.astype(np.intp)]
    return mat, np.ones(mat.shape, dtype=bool)


def rows(blocks: list[Block]) -> bytes:
    """Join the blocks of each row and return all rows as one byte string."""
    if not blocks or blocks[0][0].shape[0] == 0:
        return b""
    mat = np.hstack([b[0] for b in blocks])
    mask = np.hstack([b[1] for b in blocks])
    return mat[mask].tobytes()
