"""Shared helpers of the host tests: the links a fake board can appear on, and the bench value.

(A uniquely named module rather than ``conftest`` so test modules of other folders that also
put their folder on ``sys.path`` can never shadow it.)
"""

from __future__ import annotations

from dataclasses import dataclass

from fakedevice import FakeDevice, make_link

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
