"""Shared by every unit test: ``tests/support`` (helpers such as :mod:`fuzzing`) on the path.

Only that folder goes on ``sys.path``: ``tests/`` itself would let ``tests/protocol`` and
``tests/host`` shadow the real packages.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE / "support"))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """In a parallel run, keep the tests that share an expensive fixture on one worker: those
    of a folder whose conftest builds something once per session (the C core's builds), and
    those of a module with a module-scoped fixture (a simulated run made once), so that it is
    built once rather than once per worker."""
    if not config.pluginmanager.hasplugin("xdist"):
        return
    for item in items:
        if HERE not in item.path.parents:
            continue
        info = getattr(item, "_fixtureinfo", None)
        defs = info.name2fixturedefs.values() if info is not None else ()
        scopes = {d[-1].scope: d[-1].baseid for d in defs if d and d[-1].baseid}
        if "session" in scopes:
            item.add_marker(pytest.mark.xdist_group(f"session:{scopes['session']}"))
        elif "module" in scopes:
            item.add_marker(pytest.mark.xdist_group(f"module:{item.path.relative_to(HERE)}"))


def pytest_pyfunc_call(pyfuncitem: pytest.Function) -> bool | None:
    """A test marked ``pure_python`` looks into the model's Python code (a profile hook,
    a subclass or a patched method of a model class): under a compiled build it runs in a
    child pytest on the pure-Python build (``OPWS_PURE_PYTHON=1``), which must pass."""
    if pyfuncitem.get_closest_marker("pure_python") is None:
        return None
    from protocol._native import PURE_ENV, build_name

    if build_name() != "compiled":
        return None
    config = pyfuncitem.config
    command = [sys.executable, "-m", "pytest", pyfuncitem.nodeid, "-q", "--no-header", "-p"]
    command += ["no:cacheprovider", "-o", "addopts=--import-mode=importlib -p no:xdist"]
    env = {**os.environ, PURE_ENV: "1"}
    child = subprocess.run(
        command, cwd=config.rootpath, env=env, capture_output=True, text=True, timeout=600
    )
    if child.returncode != 0:
        pytest.fail(
            f"on the pure-Python build (child pytest, exit {child.returncode}):\n"
            f"{child.stdout}{child.stderr}",
            pytrace=False,
        )
    return True
