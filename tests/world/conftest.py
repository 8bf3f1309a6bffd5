"""Helpers for the world tests: an independent quadrature decoder and profile builders."""

from __future__ import annotations

import copy
import tomllib
from collections.abc import Callable
from importlib import resources
from typing import Any

import numpy as np
import pytest

# Gray code position of (A, B): forward is 00 -> 10 -> 11 -> 01 -> 00.
_POS = {(0, 0): 0, (1, 0): 1, (1, 1): 2, (0, 1): 3}


def wheel_states(line: np.ndarray, level: np.ndarray, wheel: int) -> np.ndarray:
    """Gray position (0..3) after each edge of one wheel, both lines low at the start."""
    m = (line // 2) == wheel
    ln, lv = (line[m] % 2).astype(int), level[m].astype(int)
    n = ln.size
    a = np.zeros(n, int)
    b = np.zeros(n, int)
    idx = np.arange(n)
    for which, arr in ((0, a), (1, b)):
        sel = np.where(ln == which, idx, -1)
        last = np.maximum.accumulate(sel)
        arr[:] = np.where(last >= 0, lv[np.maximum(last, 0)], 0)
    table = np.array([[0, 3], [1, 2]])  # table[a][b]
    return table[a, b]


def decode(line: np.ndarray, level: np.ndarray, wheel: int) -> tuple[int, int]:
    """(net count, illegal transitions) of one wheel from its edge list."""
    states = np.concatenate(([0], wheel_states(line, level, wheel)))
    d = np.diff(states) % 4
    return int(np.sum(d == 1) - np.sum(d == 3)), int(np.sum((d == 0) | (d == 2)))


@pytest.fixture
def gray() -> Callable[..., np.ndarray]:
    return wheel_states


@pytest.fixture
def quad() -> Callable[..., tuple[int, int]]:
    return decode


def builtin_profile(name: str) -> dict[str, Any]:
    text = resources.files("firmware_model.world.profiles").joinpath(f"{name}.toml").read_text()
    return tomllib.loads(text)


@pytest.fixture
def profile_dict() -> Callable[..., dict[str, Any]]:
    """A built-in profile as a dict, with dotted-path overrides: ``("geometry.alpha_deg", 1)``."""

    def make(name: str = "ideal", **overrides: Any) -> dict[str, Any]:
        d = copy.deepcopy(builtin_profile(name))
        for path, value in overrides.items():
            keys = path.split("__")
            node = d
            for k in keys[:-1]:
                node = node[k]
            node[keys[-1]] = value
        return d

    return make
