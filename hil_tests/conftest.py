"""Fixtures of the HIL suite: boards on every link, host sessions, and leak checks.

Every test here is marked ``hil`` (long ones also ``slow``); collection fails otherwise.
``opws serve`` runs in its own process wherever a real host would be separate (pty, TCP, slcan);
the python-can virtual bus exists inside one process only, so there the board's server runs
in a thread. Every board a test starts is stopped at its end (SIGTERM, then kill), and an
autouse check fails a test that leaves a thread, a file descriptor or a child process behind.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from hilbench import (
    LINKS,
    Board,
    BoardSpec,
    HostSession,
    StartBoard,
    start_board,
    terminate_all,
)

HERE = Path(__file__).parent


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Refuse a test of this folder that is not marked ``hil``."""
    for item in items:
        if HERE in item.path.parents and item.get_closest_marker("hil") is None:
            raise pytest.UsageError(f"{item.nodeid}: every HIL test must be marked hil")


def _fds() -> dict[int, str]:
    out = {}
    for name in os.listdir("/proc/self/fd"):
        try:
            out[int(name)] = os.readlink(f"/proc/self/fd/{name}")
        except OSError:
            continue  # the directory handle of listdir itself, already closed
    return out


def _children() -> set[int]:
    """Processes whose parent is this one (including zombies not yet reaped)."""
    me = os.getpid()
    out = set()
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            stat = Path(f"/proc/{name}/stat").read_text()
        except OSError:
            continue
        # "pid (comm) state ppid ...": comm may hold spaces and parentheses.
        fields = stat.rpartition(")")[2].split()
        if len(fields) > 1 and int(fields[1]) == me:
            out.add(int(name))
    return out


@pytest.fixture(autouse=True)
def no_leaks() -> Iterator[None]:
    """Fail a test that leaves a thread, a file descriptor (port, socket, pipe) or a child
    process behind."""
    threads = set(threading.enumerate())
    fds = _fds()
    children = _children()
    yield
    deadline = time.monotonic() + 5.0
    while True:
        new_threads = [t for t in threading.enumerate() if t not in threads and t.is_alive()]
        now = _fds()
        new_fds = {fd: target for fd, target in now.items() if fds.get(fd) != target}
        new_children = _children() - children
        if not (new_threads or new_fds or new_children):
            return
        if time.monotonic() > deadline:
            break
        time.sleep(0.02)
    pytest.fail(
        f"leaked threads {[t.name for t in new_threads]}, open fds {new_fds}, "
        f"child processes {sorted(new_children)}"
    )


@pytest.fixture
def start(tmp_path: Path) -> Iterator[StartBoard]:
    """``start(link, spec=BoardSpec(), **spec_fields)`` starts a board; all are stopped at the
    end of the test, whatever happened (SIGTERM, then kill)."""
    boards: list[Board] = []

    def _start(link: str, spec: BoardSpec | None = None, **fields: object) -> Board:
        spec = spec or BoardSpec(**fields)  # type: ignore[arg-type]
        board = start_board(link, spec, tmp_path)
        boards.append(board)
        return board

    try:
        yield _start
    finally:
        terminate_all([b.server for b in boards])


@pytest.fixture(params=LINKS)
def link(request: pytest.FixtureRequest) -> str:
    """Every link of the bench: pty, tcp, slcan (python-can's client), virtual (in-process)."""
    return str(request.param)


@pytest.fixture
def board(link: str, start: StartBoard) -> Board:
    """The default board (ideal profile, 200 ms bias estimation, paced at speed 1) on each
    link."""
    return start(link)


@pytest.fixture
def session(board: Board) -> Iterator[HostSession]:
    """A host session (device, monitor, side channels, driver) on ``board``."""
    with HostSession(board) as s:
        yield s
