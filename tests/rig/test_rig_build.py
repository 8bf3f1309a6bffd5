"""The compiled build (``setup.py``: the run path through mypyc) against its source: the
pure-Python build (``OPWS_PURE_PYTHON=1``, in a child process) writes the same files, byte for
byte, and the same statistics but for the wall clock, on the engines' hard cases (dense edges,
an overload that loses edges and overruns the gyro UART, host commands mid-run, the CAN link).

In a pure-Python install (no C compiler at install time) there is nothing to compare and the
tests skip, unless ``OPWS_REQUIRE_COMPILED=1`` (set by CI, which installs a compiler): then a
missing compiled build is a failure.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from test_rig_engines import CASES

from firmware_model.rig import BoardSetup, simulate
from protocol._native import PURE_ENV, build_name, compiled

HERE = Path(__file__).parent
WALL_KEYS = ("wall_seconds", "realtime_factor")
#: Modules of the run path that the compiled build must have compiled.
RUN_PATH = (
    "firmware_model.mcu._core",
    "firmware_model.mcu._batch",
    "firmware_model.firmware._device",
    "firmware_model.firmware._odometry",
    "firmware_model.world._world",
    "firmware_model.rig._rig",
    "protocol.bulk",
)

#: The child: the same case on the pure-Python build (argv: case, engine, out dir, path...).
CHILD = """
import sys
sys.path[:0] = sys.argv[4:]
from protocol._native import compiled
from test_rig_engines import CASES
from firmware_model.rig import BoardSetup, simulate
kw = dict(CASES[sys.argv[1]])
run = {k: kw.pop(k) for k in ("duration_s", "requests", "window_s") if k in kw}
simulate(BoardSetup(**kw), **run, out_dir=sys.argv[3], engine=sys.argv[2], world_process=False)
ours = [m for n, m in sys.modules.items() if n.startswith(("protocol.", "firmware_model."))]
assert len(ours) > 50 and not [m for m in ours if compiled(m)], "a compiled module ran"
"""


@pytest.fixture(autouse=True)
def _compiled_build() -> None:
    if build_name() == "compiled":
        return
    if os.environ.get("OPWS_REQUIRE_COMPILED", "") not in ("", "0"):
        pytest.fail(
            "OPWS_REQUIRE_COMPILED is set but this install runs pure Python: no compiled "
            "module was built (see the install's log: a C compiler and mypyc are needed)"
        )
    pytest.skip("a pure-Python install: there is no compiled build to compare")


def _stats(out: Path) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads((out / "stats.json").read_text())
    for key in WALL_KEYS:
        doc["summary"].pop(key)
    return doc


@pytest.mark.parametrize(
    ("case", "engine"), [*((c, "fast") for c in sorted(CASES)), ("dense-edges", "reference")]
)
def test_the_pure_build_writes_the_same_files(case: str, engine: str, tmp_path: Path) -> None:
    kw = dict(CASES[case])
    run = {k: kw.pop(k) for k in ("duration_s", "requests", "window_s") if k in kw}
    compiled_out, pure_out = tmp_path / "compiled", tmp_path / "pure"
    # The compiled build with the world in a second process, the pure one in process.
    simulate(BoardSetup(**kw), **run, out_dir=compiled_out, engine=engine, world_process=True)
    assert all(compiled(sys.modules[m]) for m in RUN_PATH)
    paths = [str(HERE), str(HERE.parent / "support")]
    command = [sys.executable, "-c", CHILD, case, engine, str(pure_out), *paths]
    child = subprocess.run(
        command, env={**os.environ, PURE_ENV: "1"}, cwd=tmp_path, capture_output=True, text=True
    )
    assert child.returncode == 0, child.stderr
    names = json.loads((compiled_out / "stats.json").read_text())["files"]
    assert names and names == json.loads((pure_out / "stats.json").read_text())["files"]
    for name in names:
        assert (compiled_out / name).read_bytes() == (pure_out / name).read_bytes(), name
    assert _stats(compiled_out) == _stats(pure_out)
