"""Build of opws: the board model's run path compiled to C with mypyc, where it can be.

``pyproject.toml`` holds the package's metadata; this file only adds the compiled modules.
mypyc (mypy's compiler) turns the typed modules listed in :data:`COMPILED` into C extensions
that sit next to the same ``.py`` files; Python imports the extension first. The source stays
the reference: ``OPWS_PURE_PYTHON=1`` at run time imports the ``.py`` files instead
(:mod:`protocol._native`), and the tests compare both builds bit for bit.

The compiled build is skipped, and the package installs as pure Python with the same behaviour,
when any of these holds:

- ``OPWS_PURE_PYTHON=1`` is set at install time;
- the install is editable (``pip install -e .``) and ``OPWS_COMPILE=1`` is not set: compiled
  modules in a working tree would hide every later edit of their source;
- mypyc is missing from the build environment or fails (a type error it cannot compile), or
  a C extension fails to build (no C compiler: each extension is optional).
"""

from __future__ import annotations

import os
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from setuptools import setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent

#: Packages whose modules are compiled, with the modules left out of each and why.
COMPILED: dict[str, tuple[str, ...]] = {
    # The MCU kernel and peripherals: the cycle-level run loop. Cost subclasses int, which
    # mypyc cannot compile; _testing and _trace are for tests and debugging only.
    "firmware_model/mcu": ("_costs", "_errors", "_testing", "_trace"),
    # The firmware: the 1 kHz tick, stream, TX, gyro input. Left out: the error tree (it
    # subclasses builtin exceptions), the golden-vector writer, the float reference and
    # the synthetic inputs of the tests.
    "firmware_model/firmware": ("_errors", "_vectors", "_reference", "_synth"),
    # The world's run (physics, edges, gyro bytes) and the rig that hands it to the MCU.
    "firmware_model/world": ("_errors", "_schema", "_loader", "_files", "_kvh", "_ascii"),
    "firmware_model/rig": ("_errors", "_setup", "_factory", "_remote"),
    # The wire codec (the host's decoding and opws simulate's estimate).
    "protocol": ("errors", "atomic", "c_header", "dbc", "spec", "vectors", "linkload", "_native"),
}


def compiled_sources() -> list[str]:
    """The ``.py`` files mypyc compiles (relative to the project, in a stable order)."""
    out = []
    for package, skip in COMPILED.items():
        for path in sorted((HERE / package).glob("*.py")):
            if path.stem != "__init__" and path.stem not in skip:
                out.append(path.relative_to(HERE).as_posix())
    return out


#: setup.py commands that build extensions (the others, such as the metadata that pip asks
#: for first, skip mypyc's type check and code generation).
_BUILDS = ("build", "build_ext", "bdist_wheel", "editable_wheel", "install", "develop")


def _flag(name: str) -> bool:
    return os.environ.get(name, "") not in ("", "0")


def _wanted() -> bool:
    if _flag("OPWS_PURE_PYTHON") or not any(arg in _BUILDS for arg in sys.argv):
        return False
    editable = any(a in ("editable_wheel", "develop", "--inplace", "-i") for a in sys.argv)
    return not editable or _flag("OPWS_COMPILE")


def _extensions() -> list[Any]:
    if not _wanted():
        return []
    try:
        from mypyc.build import mypycify
    except ImportError:
        print("opws: mypyc is not installed: building pure Python", file=sys.stderr)
        return []
    # multi_file: a C file per module, compiled in parallel (BuildExt); opt_level 2: a
    # shorter compile than 3 (a one-file build at 3 took about 8 minutes on one core).
    # group_name: the shared library of every compiled module goes into the protocol package
    # (protocol/_compiled__mypyc), not beside the packages as a top-level module of its own
    # (which an editable install cannot import). A compiled module's __file__ then names a
    # place under protocol/: data files are found through importlib.resources instead.
    try:
        exts = mypycify(
            compiled_sources(), opt_level="2", multi_file=True, group_name="protocol._compiled"
        )
    except (Exception, SystemExit) as exc:  # mypyc exits on a type error it cannot compile
        print(f"opws: mypyc failed ({exc!r}): building pure Python", file=sys.stderr)
        return []
    for ext in exts:
        ext.optional = True  # no compiler: the module stays Python
        # mypyc writes a dotted group's headers into build/<package>/ but includes them from
        # build/ (mypy 1.x-2.x with multi_file): name that folder too.
        ext.include_dirs.append(os.path.join("build", "protocol"))
    return exts


class BuildExt(build_ext):
    """build_ext with the C files of an extension compiled on every core at once (mypyc's
    shared library is one extension of many files; compiling it is most of the install's
    time: about 110 s on one core of this project's machine)."""

    def build_extensions(self) -> None:
        jobs = os.cpu_count() or 1
        serial = self.compiler.compile

        def compile_all(sources: list[str], *args: Any, **kwargs: Any) -> list[str]:
            if jobs < 2 or len(sources) < 2:
                return serial(sources, *args, **kwargs)  # type: ignore[no-any-return]
            with ThreadPoolExecutor(jobs) as pool:
                parts = pool.map(lambda src: serial([src], *args, **kwargs), sources)
                return [obj for objs in parts for obj in objs]

        self.compiler.compile = compile_all  # type: ignore[method-assign]
        super().build_extensions()


setup(ext_modules=_extensions(), cmdclass={"build_ext": BuildExt})
