"""A board under test on one link, and a host session against it.

:class:`BoardSpec` says what to serve (profile, seed, settings, pacing, faults) and turns it
into ``opws serve`` options, or into :class:`ServeOptions` for the in-process virtual bus.
:func:`start_board` starts it; :class:`HostSession` opens the host library's device with a
monitor, the two side channels and a driver, and closes them in the right order.
"""

from __future__ import annotations

import contextlib
import itertools
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import host
from firmware_model.bench.faults import FaultSpec
from firmware_model.bench.server import ServeOptions
from hilbench._driver import Driver
from hilbench._monitor import PoseMonitor
from hilbench._serve import ServeProcess, ServeUrls, ThreadServer
from hilbench._side import DriveClient, TruthMonitor

#: The links of the bench: serial on a pty and on TCP, CAN through an slcan adapter on a pty
#: (python-can's own slcan client) and python-can's virtual bus (in-process).
LINKS = ("pty", "tcp", "slcan", "virtual")
CAN_LINKS = ("slcan", "virtual")
_channels = itertools.count()


@dataclass(frozen=True)
class BoardSpec:
    """What ``opws serve`` runs. The defaults keep a case short: the ``ideal`` profile (a
    quantisation-only error budget) and a 200 ms gyro bias estimation.

    Attributes:
        profile, scenario, seed, calibration: the world and the factory calibration.
        settings: factory configuration overrides (``--set NAME=VALUE``).
        truth_rate_hz: truth lines per simulated second (serve's default: the tests
            interpolate between them, far within any bound at the speeds they drive).
        speed: wall-clock pacing factor (ignored when ``free_run``).
        free_run: run as fast as possible with back-pressure.
        faults: ``--faults`` text.
        capture: file receiving every byte the board sent (serial links).
        duration_s: stop after this much simulated time.
        decoder: ``exti`` or ``timer``; ``None`` leaves serve's default.
    """

    profile: str = "ideal"
    scenario: str = "idle"
    seed: int = 1
    calibration: str = "true"
    settings: tuple[tuple[str, str], ...] = (("bias_time_ms", "200"),)
    truth_rate_hz: float = 100.0
    speed: float = 1.0
    free_run: bool = False
    faults: str = ""
    capture: Path | None = None
    duration_s: float | None = None
    decoder: str | None = None
    extra: tuple[str, ...] = field(default=())

    def args(self, link: str) -> list[str]:
        """``opws serve`` options for ``link`` (pty, tcp, slcan)."""
        port = {"pty": ["--link", "serial", "--port", "pty"],
                "tcp": ["--link", "serial", "--port", "tcp:0"],
                "slcan": ["--link", "can", "--port", "slcan"]}[link]  # fmt: skip
        out = [*port, "--profile", self.profile, "--scenario", self.scenario]
        out += ["--seed", str(self.seed), "--calibration", self.calibration]
        out += ["--truth-rate", f"{self.truth_rate_hz:g}"]
        for name, value in self.settings:
            out += ["--set", f"{name}={value}"]
        out += ["--free-run"] if self.free_run else ["--speed", f"{self.speed:g}"]
        if self.faults:
            out += ["--faults", self.faults]
        if self.capture is not None:
            out += ["--capture", str(self.capture)]
        if self.duration_s is not None:
            out += ["--duration", f"{self.duration_s:g}"]
        if self.decoder is not None:
            out += ["--decoder", self.decoder]
        return [*out, *self.extra]

    def options(self, channel: str) -> ServeOptions:
        """The same board for :class:`ThreadServer` on the virtual bus ``channel``."""
        kwargs: dict[str, object] = {}
        if self.decoder is not None:
            kwargs["decoder"] = self.decoder
        return ServeOptions(
            link="can",
            port=f"virtual:{channel}",
            scenario=self.scenario,
            profile=self.profile,
            seed=self.seed,
            speed=self.speed,
            free_run=self.free_run,
            faults=FaultSpec.parse(self.faults),
            calibration=self.calibration,
            config=dict(self.settings),
            truth_rate_hz=self.truth_rate_hz,
            duration_s=self.duration_s,
            capture=self.capture,
            **kwargs,  # type: ignore[arg-type]
        )


@dataclass
class Board:
    """A board serving on ``link``.

    Attributes:
        link: one of :data:`LINKS`.
        server: the ``opws serve`` process, or the in-process server (virtual bus).
        spec: what it serves.
    """

    link: str
    server: ServeProcess | ThreadServer
    spec: BoardSpec

    @property
    def urls(self) -> ServeUrls:
        return self.server.urls

    @property
    def is_can(self) -> bool:
        return self.link in CAN_LINKS

    @property
    def pty_path(self) -> Path | None:
        """The pty symlink a serial or slcan host opens (None on TCP and the virtual bus)."""
        url = self.urls.host
        if self.link == "pty":
            return Path(url)
        if self.link == "slcan":
            return Path(url.removeprefix("can://slcan").partition("?")[0])
        return None

    def stop(self) -> int:
        return self.server.stop()


#: The ``start`` fixture: ``start(link, spec=None, **BoardSpec fields) -> Board``.
StartBoard = Callable[..., Board]


def start_board(link: str, spec: BoardSpec, folder: Path) -> Board:
    """Start ``spec`` on ``link``: ``opws serve`` in a child process (stderr into ``folder``),
    or, for the virtual bus, its server in a thread on a channel unique to this process."""
    if link == "virtual":
        channel = f"hil-{os.getpid()}-{next(_channels)}"
        return Board(link, ThreadServer(spec.options(channel)), spec)
    n = next(_channels)
    return Board(link, ServeProcess(spec.args(link), folder / f"serve-{link}-{n}.err"), spec)


class HostSession:
    """The host side of a case: the device (host library), its monitor, both side channels
    and the driver. Close it (or use ``with``) before the board stops.

    Args:
        board: the board to connect to.
        tap: let the monitor keep every raw chunk received.
        device_options: keyword options of :class:`host.Device` (timeout, retries...).
    """

    def __init__(self, board: Board, tap: bool = False, **device_options: object) -> None:
        self.board = board
        self._closers: list[Callable[[], None]] = []
        try:
            self.truth = TruthMonitor(board.urls.truth)
            self._closers.append(self.truth.close)
            self.drive = DriveClient(board.urls.drive)
            self._closers.append(self.drive.close)
            device_options.setdefault("timeout", 1.0)
            device_options.setdefault("retries", 3)
            self.dev = host.Device(board.urls.host, **device_options)  # type: ignore[arg-type]
            self._closers.append(self.dev.close)
            self.monitor = PoseMonitor(self.dev, tap=tap)
            self.driver = Driver(self.dev, self.monitor, self.drive, self.truth)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Close the device, then the side channels (idempotent, never raises)."""
        for close in reversed(self._closers):
            with contextlib.suppress(Exception):
                close()
        self._closers.clear()

    def __enter__(self) -> HostSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
