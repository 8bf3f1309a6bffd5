"""Which build runs: the modules compiled to C by mypyc (see ``setup.py``), or their source.

An install with a C compiler builds the board model's run path, and the wire codec, as C
extensions beside the same ``.py`` files; Python imports an extension before a source file.
``OPWS_PURE_PYTHON=1`` in the environment reverses that for this project's packages: every
module is imported from its ``.py`` file, the reference the compiled build is tested against
(same inputs, same bytes). Set it to debug or profile at the source line, or to run a changed
source without rebuilding.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys
from collections.abc import Sequence
from importlib.machinery import ModuleSpec
from pathlib import Path
from types import ModuleType

#: The packages that may hold compiled modules.
PACKAGES = ("protocol", "firmware_model")
#: The environment variable that asks for the pure-Python build.
PURE_ENV = "OPWS_PURE_PYTHON"


def pure_python_requested() -> bool:
    """``OPWS_PURE_PYTHON`` is set to something other than empty or ``0``."""
    return os.environ.get(PURE_ENV, "") not in ("", "0")


class SourceFirstFinder(importlib.abc.MetaPathFinder):
    """Finds a module of :data:`PACKAGES` built as an extension at its ``.py`` file instead."""

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> ModuleSpec | None:
        if path is None or fullname.partition(".")[0] not in PACKAGES:
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.origin is None:
            return None
        if not isinstance(spec.loader, importlib.machinery.ExtensionFileLoader):
            return None
        source = Path(spec.origin).with_name(fullname.rpartition(".")[2] + ".py")
        if not source.is_file():
            return None
        return importlib.util.spec_from_file_location(fullname, source)


def install() -> None:
    """Put :class:`SourceFirstFinder` first on ``sys.meta_path`` if the pure build is asked
    for (once). Importing this module calls it: ``protocol`` and ``firmware_model`` import
    it before their other modules."""
    if pure_python_requested() and not any(isinstance(f, SourceFirstFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, SourceFirstFinder())


def compiled(module: ModuleType) -> bool:
    """``module`` was loaded from a C extension."""
    origin = getattr(module.__spec__, "origin", None) or ""
    return origin.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES))


def build_name() -> str:
    """``compiled`` when the MCU kernel (the run path's first module) would be imported from a
    C extension, else ``pure Python`` (found without importing the model: ``opws --version``
    stays quick)."""
    if pure_python_requested():
        return "pure Python"
    import firmware_model

    mcu = Path(firmware_model.__file__).parent / "mcu"
    spec = importlib.machinery.PathFinder.find_spec("firmware_model.mcu._core", [str(mcu)])
    loader = spec.loader if spec is not None else None
    if isinstance(loader, importlib.machinery.ExtensionFileLoader):
        return "compiled"
    return "pure Python"


install()
