"""The rig's queue of ground truth: samples appended as the world hands them out, taken by
the rig's windows, without a copy or a concatenation per window.

At 1 ms windows every window's truth is the sample left over from the previous hand-out plus
most of the new one: joined and cut with numpy that costs a few dozen small calls per window.
Here the samples go into one buffer per column and a window takes a view of it; a full buffer
is replaced by a new one (the samples not taken yet copied over), never written again, so
the views handed out stay valid.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from firmware_model.rig._output import Truth
from firmware_model.rig._tum import TumRows

I64 = npt.NDArray[np.int64]

#: Samples a buffer holds at least (10 kHz truth: 0.4 s).
_CAPACITY = 4096
#: Columns: the sample's cycle, O_C, O_R, heading, and the end of its truth.tum row in the
#: queue's text (bytes since the first row ever appended), when the rows come formatted.
_TYPES = (np.int64, *[np.float64] * 5, np.int64)


class TruthQueue:
    """Truth samples in cycle order, appended in batches and taken up to a cycle."""

    def __init__(self) -> None:
        self._cols = [np.zeros(_CAPACITY, t) for t in _TYPES]
        self._read = 0  # first sample not taken
        self._write = 0  # first free slot
        self._last = 0  # cycle of the last sample appended
        # truth.tum rows of the samples not taken (all appended batches had rows, or none).
        self._rows: bool | None = None
        self._text = bytearray()
        self._text_at = 0  # offset of _text[0] since the first row ever appended

    def __len__(self) -> int:
        return self._write - self._read

    def append(self, cols: Sequence[npt.NDArray[np.generic]], rows: TumRows | None) -> None:
        """Samples (cycle, x_c, y_c, x_r, y_r, heading), after every sample appended so far,
        with their truth.tum rows or without (the same for every batch)."""
        n = int(cols[0].size)
        if n == 0:
            return
        if self._rows is None:
            self._rows = rows is not None
        elif self._rows != (rows is not None):
            raise ValueError("truth rows: every batch comes formatted, or none does")
        if self._write + n > self._cols[0].size:
            self._grow(n)
        a, b = self._write, self._write + n
        if len(cols) != 6:
            raise ValueError(f"truth: expected 6 columns, got {len(cols)}")
        out = self._cols
        out[0][a:b] = cols[0]
        out[1][a:b] = cols[1]
        out[2][a:b] = cols[2]
        out[3][a:b] = cols[3]
        out[4][a:b] = cols[4]
        out[5][a:b] = cols[5]
        self._last = int(cols[0][n - 1])
        if rows is not None:
            end = self._text_at + len(self._text)
            self._cols[6][a:b] = rows.ends + end
            self._text += rows.data
        self._write = b

    def _grow(self, n: int) -> None:
        """New buffers with room for ``n`` more samples; the samples not taken move over."""
        live = len(self)
        size = max(_CAPACITY, 2 * (live + n))
        new = [np.zeros(size, t) for t in _TYPES]
        for old, col in zip(self._cols, new, strict=True):
            col[:live] = old[self._read : self._write]
        self._cols = new
        self._read, self._write = 0, live

    def take(self, before: int) -> Truth:
        """The samples with ``cycle < before`` not taken yet (views of the buffers)."""
        a = self._read
        cyc = self._cols[0]
        if a == self._write or cyc[a] >= before:
            return Truth.empty()
        w = self._write
        b = w if self._last < before else a + int(cyc[a:w].searchsorted(before, "left"))
        self._read = b
        cols = self._cols
        rows = None
        if self._rows:
            ends = cols[6][a:b]
            cut = int(ends[-1]) - self._text_at
            start = self._text_at
            rows = TumRows(bytes(self._text[:cut]), ends - start)
            del self._text[:cut]
            self._text_at += cut
        return Truth(
            cyc[a:b], cols[1][a:b], cols[2][a:b], cols[3][a:b], cols[4][a:b], cols[5][a:b], rows
        )
