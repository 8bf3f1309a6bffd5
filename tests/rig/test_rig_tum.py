"""The vectorised TUM writer prints every number exactly as Python's ``%.{d}f`` does."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from firmware_model.rig._tum import TumRows, fixed_columns, tum_rows

#: Ties and near-ties of the last decimal, signed zeros, huge and non-finite values.
SPECIAL = [0.0, -0.0, -1e-12, 5e-10, -5e-10, 2.5e-9, 1.0000000005, 0.125, -2.5, 1e15, -3e17]
SPECIAL += [1e300, math.inf, -math.inf, math.nan, 0.49999999999999994, 999999.9999995]


@pytest.mark.parametrize("decimals", [0, 1, 2, 3, 6, 9, 12])
def test_numbers_read_as_python_formats_them(decimals: int) -> None:
    rng = np.random.Generator(np.random.PCG64(decimals))
    values = np.concatenate(
        (
            np.array(SPECIAL),
            np.arange(-400, 400) / 2 * 10.0**-decimals,  # every tie of the last decimal
            rng.standard_normal(3000) * 10.0 ** rng.integers(-14, 16, 3000),
        )
    )
    text = fixed_columns([(values, decimals), b"\n"])
    assert text == b"".join(f"{v:.{decimals}f}\n".encode() for v in values.tolist())


def test_tum_rows_match_the_row_by_row_format() -> None:
    rng = np.random.Generator(np.random.PCG64(1))
    n = 2000
    t = np.arange(n) * 1e-4 + 3.0
    x, y, h = (rng.standard_normal(n) * 10.0 for _ in range(3))
    x[:3] = [-0.0, math.nan, 1e12]
    qz, qw = np.sin(h / 2).tolist(), np.cos(h / 2).tolist()
    expect = "".join(
        f"{a:.6f} {b:.9f} {c:.9f} 0 0 0 {d:.9f} {e:.9f}\n"
        for a, b, c, d, e in zip(t.tolist(), x.tolist(), y.tolist(), qz, qw, strict=True)
    ).encode()
    assert tum_rows(t, x, y, h) == expect
    assert tum_rows(t[:0], x[:0], y[:0], h[:0]) == b""


def test_rows_cut_and_joined_are_the_rows_of_the_cut_columns() -> None:
    """``TumRows`` cut anywhere and joined again: the rows ``tum_rows`` prints for those
    samples (the rig hands out the world's process's rows window by window)."""
    rng = np.random.Generator(np.random.PCG64(2))
    n = 300
    cols = [np.arange(n) * 1e-4, *(rng.standard_normal(n) for _ in range(3))]
    cols[1][7] = math.nan  # a row formatted by Python
    rows = TumRows.of(*cols)
    assert len(rows) == n and rows.data == tum_rows(*cols)
    cuts = [0, 1, 1, 7, 8, 150, 299, 300]
    parts = [rows.select(a, b) for a, b in itertools.pairwise(cuts)]
    for (a, b), part in zip(itertools.pairwise(cuts), parts, strict=True):
        assert part.data == tum_rows(*(c[a:b] for c in cols)) and len(part) == b - a
    joined = TumRows.concatenate([p for p in parts if len(p)])
    assert joined.data == rows.data and joined.ends.tolist() == rows.ends.tolist()
    again = joined.select(5, 160)
    assert again.data == tum_rows(*(c[5:160] for c in cols))
