"""Serial transport: any port pyserial opens (device paths, ``socket://``, ``loop://``, ``spy://``)."""

from __future__ import annotations

import contextlib
import os
import select
import time

import serial

from host._link import Item, SerialLinkDecoder
from host._transport import Transport
from host._url import DeviceUrl
from host.errors import LinkLostError, PortOpenError, UrlError

DEFAULT_BAUDRATE = 921_600
#: Most bytes taken by one read.
_READ_SIZE = 65536
#: Longest time spent discarding bytes a tty held before it was opened, s.
_STALE_LIMIT_S = 0.25
#: A read shorter than this after opening means the backlog is drained, bytes.
_STALE_READ = 1024
#: No byte for this long after opening means there is no backlog, s.
_STALE_QUIET_S = 0.002


class SerialTransport(Transport):
    """A byte-stream link decoded with :class:`protocol.StreamDecoder`.

    Ports with a file descriptor (a POSIX tty or pty, ``socket://``, ``spy://`` of a tty) are
    waited on with ``select`` for the exact remaining time and then read without blocking;
    other pyserial handlers (``loop://``) are read with their timeout set to it.
    """

    link = "serial"

    def __init__(self, url: DeviceUrl) -> None:
        super().__init__(url)
        baudrate = url.option_int("baudrate", DEFAULT_BAUDRATE)
        if baudrate <= 0:
            raise UrlError(f"{url.text}: option baudrate: expected a positive integer")
        is_path = "://" not in url.target
        try:
            self._port = serial.serial_for_url(
                url.target, baudrate=baudrate, timeout=0, write_timeout=2.0, exclusive=is_path
            )
        except ValueError as err:
            raise UrlError(f"{url.text}: {err}") from err
        except (serial.SerialException, OSError) as err:
            raise PortOpenError(f"cannot open {url.text}: {err}") from err
        # A port with a file descriptor (a POSIX tty, socket://) is waited on with select for
        # exactly the time left, then read without blocking: one read takes all that is there.
        self._fd: int | None = None
        try:
            self._fd = int(self._port.fileno())
        except (AttributeError, OSError, ValueError, TypeError, NotImplementedError):
            self._fd = None  # loop:// and other handlers: read with a timeout instead
        self._timeout: float | None = 0
        self._decoder = SerialLinkDecoder()
        self.stale_bytes = 0
        if is_path and self._fd is not None:
            self._drop_stale()

    def _drop_stale(self) -> None:
        """Discard what a tty buffered before we opened it (pyserial flushes only part of it).

        A backlog (a pty whose writer went on while nobody read, a USB adapter's buffer) is
        the past: poses the user never asked for, and bytes that would delay the handshake's
        reply. It comes in full reads; the live stream comes in small ones. Reading stops at the
        first read shorter than :data:`_STALE_READ`, a quiet :data:`_STALE_QUIET_S`, or after
        :data:`_STALE_LIMIT_S`; the bytes are counted in ``stats()["stale_bytes"]``.
        """
        assert self._fd is not None
        deadline = time.monotonic() + _STALE_LIMIT_S
        try:
            while time.monotonic() < deadline:
                if not select.select([self._fd], [], [], _STALE_QUIET_S)[0]:
                    break
                data = os.read(self._fd, 65536)
                self.stale_bytes += len(data)
                if len(data) < _STALE_READ:
                    break
        except OSError:
            pass  # a vanished port shows on the first real read

    def _recv_internal(self, timeout: float) -> list[Item]:
        port = self._port
        try:
            if self._fd is not None:
                ready, _, _ = select.select([self._fd], [], [], timeout)
                if not ready:
                    return []
                data = port.read(_READ_SIZE)
            else:
                if self._timeout != timeout:
                    port.timeout = timeout
                    self._timeout = timeout
                data = port.read(max(1, port.in_waiting))
                if data and port.in_waiting:
                    data += port.read(port.in_waiting)
        except (serial.SerialException, OSError, TypeError, AttributeError) as err:
            # TypeError/AttributeError: pyserial touching a port closed under it.
            if self.closed:
                return []
            raise LinkLostError(f"{self.url.text}: link lost: {err}") from err
        if not data:
            return []
        self._tap(data)
        return self._decoder.feed(data)

    def _send_internal(self, frame: bytes) -> None:
        try:
            self._port.write(frame)
        except (serial.SerialException, OSError) as err:
            raise LinkLostError(f"{self.url.text}: write failed: {err}") from err

    def _close_internal(self) -> None:
        with contextlib.suppress(serial.SerialException, OSError):
            self._port.close()  # errors: the port is gone already

    def stats(self) -> dict[str, int]:
        out = self._decoder.stats()
        out["stale_bytes"] = self.stale_bytes
        return out
