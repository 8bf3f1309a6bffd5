"""Shared helpers of the host tests: the links a fake board can appear on, and the bench value.

(A uniquely named module rather than ``conftest`` so test modules of other folders that also
put their folder on ``sys.path`` can never shadow it.)
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from fakedevice import FakeDevice, make_link

from host import Pose, PoseSubscription

#: Links a fake board can appear on, with the pose rate used there (slcan's ASCII is slow).
LINKS = {"pty": 500.0, "tcp": 500.0, "can-virtual": 500.0, "slcan": 200.0}
SERIAL_LINKS = ("pty", "tcp")
VANISHING_LINKS = ("pty", "tcp", "slcan")


@dataclass
class Bench:
    """A device under test: its URL, and the fake board behind it (None for an external one)."""

    kind: str
    url: str
    fake: FakeDevice | None

    @property
    def is_can(self) -> bool:
        return self.url.startswith("can://")


def start_fake(kind: str, **options: object) -> FakeDevice:
    """A fake board on a new link of ``kind`` (stop it with ``.stop()``)."""
    options.setdefault("rate_hz", LINKS[kind])
    return FakeDevice(make_link(kind), **options)  # type: ignore[arg-type]


#: Windows a continuity check reads before it stops waiting for one the fake sent whole.
WINDOW_ATTEMPTS = 5


def sent_window(sub: PoseSubscription[Pose], n: int, fake: FakeDevice | None) -> list[Pose]:
    """``n`` poses in a row from ``sub``, from a window in which the device sent every pose.

    A fake whose thread a loaded machine starved for more than 50 steps skips the poses of
    those steps (recorded in ``fake.unsent_seqs``, flagged TX_OVERFLOW), as a board with a full
    TX buffer would: that window says nothing about the host, so another is read, up to
    WINDOW_ATTEMPTS. The last window read is returned whatever it holds, for the caller's
    assertions to judge; without a fake, the first.
    """
    poses = [sub.get() for _ in range(n)]
    for _ in range(WINDOW_ATTEMPTS - 1):
        if fake is None:
            break
        unsent = set(fake.unsent_seqs)  # a copy: the fake's thread adds to it
        if not any(poses[0].seq <= s <= poses[-1].seq for s in unsent):
            break
        poses = [sub.get() for _ in range(n)]
    return poses


#: The real simulated board on a pty: ``opws serve`` in its own process, as a robot program
#: meets it (quantisation-only errors, no bias estimation, so it is READY at once).
BOARD_ARGS = ("--port", "pty", "--profile", "ideal", "--seed", "1", "--set", "bias_time_ms=0")
#: The repository root (``python -m tools.cli`` runs from here).
REPO = Path(__file__).resolve().parents[2]


class Board:
    """``opws serve`` with :data:`BOARD_ARGS` in a child process; :attr:`url` is its host
    port. Stop it with :meth:`stop` (SIGTERM, then kill)."""

    def __init__(self, start_timeout_s: float = 60.0) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", "serve", *BOARD_ARGS],
            cwd=REPO,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
        )
        try:
            self.url = self._host_url(start_timeout_s)
        except BaseException:
            self.stop()
            raise

    def _host_url(self, timeout_s: float) -> str:
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout_s
        fd = self.proc.stdout.fileno()
        buf = b""
        while time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], 0.5)
            if not ready:
                continue
            chunk = os.read(fd, 4096)
            if not chunk:
                break
            buf += chunk
            for line in buf.decode().splitlines():
                name, _, url = line.partition(": ")
                if name == "host":
                    return url.strip()
        raise RuntimeError(f"opws serve printed no host URL in {timeout_s:g} s")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()
