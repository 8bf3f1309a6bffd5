"""Recording a device's stream: CSV, TUM trajectories, raw captures and python-can logs.

- ``csv``: one row per pose with every field (units in the column names, status decoded);
- ``tum``: ``t x y z qx qy qz qw`` per line (device time in s, metres, unit quaternion), the
  trajectory format of the TUM RGB-D benchmark that ``evo`` reads;
- ``raw``: exactly the bytes received on a serial link, which ``opws decode`` and ``file://``
  replay read;
- ``can``: every CAN frame received, in a python-can log format chosen by the file suffix
  (``.asc``, ``.blf``, ``.log``, ``.trc``...), for CAN links.

Recorders are fed from the device's reader thread and closed from any thread; ``close()``
flushes and leaves a complete file (no half-written row).
"""

from __future__ import annotations

import csv
import threading
from abc import ABC, abstractmethod
from typing import IO, TYPE_CHECKING, Any, ClassVar

from host._pose import Pose

if TYPE_CHECKING:
    from host._device import Device

FORMATS = ("csv", "tum", "raw", "can")
_SUFFIXES = {
    ".csv": "csv",
    ".tum": "tum",
    ".txt": "tum",
    ".bin": "raw",
    ".raw": "raw",
    ".capture": "raw",
    ".asc": "can",
    ".blf": "can",
    ".log": "can",
    ".trc": "can",
    ".mf4": "can",
}

CSV_COLUMNS = (
    "seq",
    "t_device_s",
    "t_host_s",
    "x_m",
    "y_m",
    "heading_rad",
    "status",
    "state",
    "flags",
    "vx_field_mps",
    "vy_field_mps",
    "omega_radps",
    "count_x",
    "count_y",
    "gyro_sum_rad",
    "lost_before",
)


def format_for_path(path: str) -> str:
    """The recording format a file name suggests (``ValueError`` listing them if none)."""
    lower = path.lower()
    for suffix, fmt in _SUFFIXES.items():
        if lower.endswith(suffix):
            return fmt
    raise ValueError(
        f"cannot tell the format of {path!r} from its suffix; give one of {', '.join(FORMATS)} "
        f"(suffixes: {', '.join(_SUFFIXES)})"
    )


class Recorder(ABC):
    """Writes what a device receives to a file; a context manager.

    Attributes:
        path: the file written.
        count: poses (csv, tum), bytes (raw) or CAN frames (can) written.
    """

    format: ClassVar[str]

    def __init__(self, path: str) -> None:
        self.path = path
        self.count = 0
        self._lock = threading.Lock()
        self._closed = False
        self._device: Device | None = None

    def attach(self, device: Device) -> Recorder:
        """Start recording what ``device`` receives from now on."""
        self.check_link(device.link)
        self._device = device
        self._subscribe(device)
        return self

    def close(self) -> None:
        """Stop recording and close the file complete; safe to call more than once."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        if self._device is not None:
            self._unsubscribe(self._device)
        with self._lock:
            self._close_file()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @classmethod
    def check_link(cls, link: str) -> None:
        """Raise ``ValueError`` if this format cannot record a ``link`` (serial or can) link."""
        return None

    @abstractmethod
    def _subscribe(self, device: Device) -> None: ...

    @abstractmethod
    def _unsubscribe(self, device: Device) -> None: ...

    @abstractmethod
    def _close_file(self) -> None: ...


class _PoseRecorder(Recorder):
    def __init__(self, path: str) -> None:
        super().__init__(path)
        self._file: IO[str] = open(path, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._header()

    def _subscribe(self, device: Device) -> None:
        device.add_callback(self.write)

    def _unsubscribe(self, device: Device) -> None:
        device.remove_callback(self.write)

    def write(self, pose: Pose) -> None:
        """Write one pose (called by the device for every pose)."""
        with self._lock:
            if self._closed:
                return
            self._row(pose)
            self.count += 1

    def _close_file(self) -> None:
        self._file.close()

    @abstractmethod
    def _header(self) -> None: ...

    @abstractmethod
    def _row(self, pose: Pose) -> None: ...


def _opt(value: float | int | None, fmt: str) -> str:
    return "" if value is None else format(value, fmt)


class CsvRecorder(_PoseRecorder):
    """One CSV row per pose; columns :data:`CSV_COLUMNS` (empty cells where not streamed)."""

    format = "csv"

    def _header(self) -> None:
        self._writer = csv.writer(self._file, lineterminator="\n")
        self._writer.writerow(CSV_COLUMNS)

    def _row(self, pose: Pose) -> None:
        v = pose.velocity
        r = pose.raw
        self._writer.writerow(
            (
                pose.seq,
                f"{pose.t_device_us * 1e-6:.6f}",
                f"{pose.t_host_s:.6f}",
                f"{pose.x_m:.6f}",
                f"{pose.y_m:.6f}",
                f"{pose.heading_rad:.9f}",
                pose.status,
                pose.state.name,
                pose.status_text,
                _opt(v.vx_mps if v else None, ".6f"),
                _opt(v.vy_mps if v else None, ".6f"),
                _opt(v.omega_radps if v else None, ".6f"),
                _opt(r.count_x if r else None, "d"),
                _opt(r.count_y if r else None, "d"),
                _opt(r.gyro_sum_rad if r else None, ".9f"),
                pose.lost_before,
            )
        )


class TumRecorder(_PoseRecorder):
    """TUM trajectory lines ``t x y z qx qy qz qw`` (device time, s; m; unit quaternion)."""

    format = "tum"

    def _header(self) -> None:
        self._file.write("# opws pose stream: t[s, device time] x y z[m] qx qy qz qw\n")

    def _row(self, pose: Pose) -> None:
        qx, qy, qz, qw = pose.quaternion_xyzw
        self._file.write(
            f"{pose.t_device_us * 1e-6:.6f} {pose.x_m:.6f} {pose.y_m:.6f} 0.000000 "
            f"{qx:.9f} {qy:.9f} {qz:.9f} {qw:.9f}\n"
        )


class RawRecorder(Recorder):
    """Exactly the bytes received on a serial link."""

    format = "raw"

    def __init__(self, path: str) -> None:
        super().__init__(path)
        self._file: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed in _close_file

    @classmethod
    def check_link(cls, link: str) -> None:
        if link != "serial":
            raise ValueError(
                "a raw capture records a serial link; record a CAN link as a python-can log "
                "(.asc, .blf, .log)"
            )

    def _subscribe(self, device: Device) -> None:
        device.add_tap(self.write)

    def _unsubscribe(self, device: Device) -> None:
        device.remove_tap(self.write)

    def write(self, data: bytes) -> None:
        with self._lock:
            if self._closed:
                return
            self._file.write(data)
            self.count += len(data)

    def _close_file(self) -> None:
        self._file.close()


class CanLogRecorder(Recorder):
    """Every CAN frame received, in the python-can log format of the file suffix."""

    format = "can"

    def __init__(self, path: str) -> None:
        super().__init__(path)
        import can

        try:
            self._logger: Any = can.Logger(path)
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from err

    @classmethod
    def check_link(cls, link: str) -> None:
        if link != "can":
            raise ValueError("a CAN log records a CAN link; record a serial link as raw (.bin)")

    def _subscribe(self, device: Device) -> None:
        device.add_tap(self.write)

    def _unsubscribe(self, device: Device) -> None:
        device.remove_tap(self.write)

    def write(self, msg: Any) -> None:
        with self._lock:
            if self._closed:
                return
            self._logger.on_message_received(msg)
            self.count += 1

    def _close_file(self) -> None:
        self._logger.stop()


_CLASSES: dict[str, type[Recorder]] = {
    "csv": CsvRecorder,
    "tum": TumRecorder,
    "raw": RawRecorder,
    "can": CanLogRecorder,
}


def open_recorder(path: str, fmt: str | None = None, device: Device | None = None) -> Recorder:
    """Create a recorder for ``path`` (format from ``fmt`` or the suffix), attached if asked.

    Raises:
        ValueError: unknown format, or one that does not fit the device's link.
        OSError: the file cannot be created.
    """
    fmt = format_for_path(path) if fmt is None else fmt
    if fmt not in _CLASSES:
        raise ValueError(f"unknown recording format {fmt!r}; valid: {', '.join(FORMATS)}")
    if device is not None:
        # Check the link before creating the file, so a refused format leaves nothing behind.
        _CLASSES[fmt].check_link(device.link)
    rec = _CLASSES[fmt](path)
    if device is not None:
        rec.attach(device)
    return rec
