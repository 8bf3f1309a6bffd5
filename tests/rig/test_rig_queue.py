"""The rig's truth queue: samples taken by any cut are those appended, in order; the views it
hands out stay as they were when its buffers fill and are replaced."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.rig._queue import TruthQueue
from firmware_model.rig._tum import TumRows


def _batches(n: int, size: int) -> list[list[np.ndarray]]:
    rng = np.random.Generator(np.random.PCG64(n))
    cycle = np.arange(n, dtype=np.int64) * 16800
    cols = [cycle, *(rng.standard_normal(n) for _ in range(5))]
    return [[c[i : i + size] for c in cols] for i in range(0, n, size)]


@pytest.mark.parametrize("rows", [False, True])
def test_cuts_return_every_sample_once_and_views_survive_new_buffers(rows: bool) -> None:
    queue = TruthQueue()
    batches = _batches(20_000, 11)  # more than one buffer's worth, in odd batches
    taken, kept = [], []
    rng = np.random.Generator(np.random.PCG64(7))
    for batch in batches:
        tum = TumRows.of(batch[0] / 1e4, *batch[1:3], batch[5]) if rows else None
        queue.append(batch, tum)
        cut = int(batch[0][-1]) + 1 - int(rng.integers(0, 3)) * 16800
        part = queue.take(cut)
        assert len(part) == 0 or part.cycle[-1] < cut
        taken.append(part)
        kept.append([a.copy() for a in (part.cycle, part.x_c_m, part.heading_rad)])
    taken.append(queue.take(1 << 62))
    kept.append([a.copy() for a in (taken[-1].cycle, taken[-1].x_c_m, taken[-1].heading_rad)])
    assert len(queue) == 0
    every = [np.concatenate([b[i] for b in batches]) for i in range(6)]
    for i, name in enumerate(("cycle", "x_c_m", "y_c_m", "x_r_m", "y_r_m", "heading_rad")):
        assert np.array_equal(np.concatenate([getattr(p, name) for p in taken]), every[i])
    for part, copy in zip(taken, kept, strict=True):  # handed-out views never overwritten
        assert np.array_equal(part.cycle, copy[0]) and np.array_equal(part.heading_rad, copy[2])
    if rows:
        text = b"".join(p.tum.data for p in taken if p.tum is not None)
        assert text == TumRows.of(every[0] / 1e4, every[1], every[2], every[5]).data
        for p in taken:  # (an empty cut is Truth.empty())
            assert len(p) == 0 or (p.tum is not None and len(p.tum) == len(p))
    else:
        assert all(p.tum is None for p in taken)


def test_batches_with_and_without_rows_are_refused() -> None:
    queue = TruthQueue()
    a, b = _batches(4, 2)
    queue.append(a, None)
    with pytest.raises(ValueError, match="formatted"):
        queue.append(b, TumRows.of(b[0] / 1e4, b[1], b[2], b[5]))
