"""The leak check of the host and HIL suites: threads, file descriptors, child processes.

Each suite's autouse fixture is ``yield from leak_check(...)``: it notes what exists before
the test and, after it, waits up to ``timeout_s`` for anything new to go away (a reader
thread joining, a port closing) before it fails the test with what is left.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest


def open_fds() -> dict[int, str]:
    """This process's open file descriptors and what each points to."""
    out = {}
    for name in os.listdir("/proc/self/fd"):
        try:
            out[int(name)] = os.readlink(f"/proc/self/fd/{name}")
        except OSError:
            continue  # the directory handle of listdir itself, already closed
    return out


def child_processes() -> set[int]:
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


def leak_check(timeout_s: float, poll_s: float, children: bool = False) -> Iterator[None]:
    """Yield once (the test runs), then fail it if it left a thread or an fd behind (and,
    with ``children``, a child process), after waiting up to ``timeout_s`` (polling every
    ``poll_s``) for them to go."""
    threads = set(threading.enumerate())
    fds = open_fds()
    kids = child_processes() if children else set()
    yield
    deadline = time.monotonic() + timeout_s
    while True:
        new_threads = [t for t in threading.enumerate() if t not in threads and t.is_alive()]
        now = open_fds()
        new_fds = {fd: target for fd, target in now.items() if fds.get(fd) != target}
        new_kids = child_processes() - kids if children else set()
        if not (new_threads or new_fds or new_kids):
            return
        if time.monotonic() > deadline:
            break
        time.sleep(poll_s)
    message = f"leaked threads {[t.name for t in new_threads]}, open fds {new_fds}"
    if children:
        message += f", child processes {sorted(new_kids)}"
    pytest.fail(message)
