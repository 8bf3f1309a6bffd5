"""Device-to-host clock mapping: offset and drift from one-way delays.

Every pose (device time at the end of its step) and every pong (device uptime when it answered)
received at host time ``h`` gives a sample ``y = h - d`` with ``d`` the device time: the true
offset plus a delay that is never negative. The smallest ``y`` in each bin of device time lies
closest to the true offset, so the estimate is a line fitted to the per-bin minima and then
lowered until no minimum lies below it: a lower envelope. Its slope is the drift (the device
clock's rate error as seen from the host clock), its value the offset; the offset includes the
smallest delay the link ever showed (a constant the host cannot separate from the offset).
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

#: Width of one bin of device time, s.
BIN_S = 0.25
#: Bins kept (the fit window): 1200 bins of 0.25 s = 5 minutes.
MAX_BINS = 1200


@dataclass(frozen=True, slots=True)
class ClockEstimate:
    """The current device-to-host clock mapping: ``host_s = offset_s + device_s * (1 + drift)``.

    Attributes:
        offset_s: host time (``time.monotonic()``) at device time 0, s, including the link's
            smallest delay.
        drift_ppm: rate of the host clock relative to the device clock minus one, ppm.
        samples: samples taken in total.
        span_s: device-time span of the fit window, s.
        jitter_s: median delay of the per-bin minima above the envelope, s.
    """

    offset_s: float
    drift_ppm: float
    samples: int
    span_s: float
    jitter_s: float

    def to_host_s(self, device_s: float) -> float:
        """Host monotonic time of device time ``device_s``."""
        return self.offset_s + device_s * (1.0 + self.drift_ppm * 1e-6)

    def to_device_s(self, host_s: float) -> float:
        """Device time at host monotonic time ``host_s``."""
        return (host_s - self.offset_s) / (1.0 + self.drift_ppm * 1e-6)


class ClockMapper:
    """Collects (device time, host receive time) samples and fits the lower envelope."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._bins: deque[tuple[float, float]] = deque(maxlen=MAX_BINS)  # (device_s, min y)
        self._bin_index: int | None = None
        self._bin_best: tuple[float, float] | None = None
        self._samples = 0
        self._cache: ClockEstimate | None = None

    def add(self, device_us: int, host_s: float) -> None:
        """One sample: something stamped ``device_us`` (µs) arrived at ``host_s`` (s)."""
        device_s = device_us * 1e-6
        y = host_s - device_s
        index = int(device_s // BIN_S)
        with self._lock:
            self._samples += 1
            if index != self._bin_index:
                if self._bin_best is not None:
                    self._bins.append(self._bin_best)
                    self._cache = None
                self._bin_index = index
                self._bin_best = (device_s, y)
            elif self._bin_best is None or y < self._bin_best[1]:
                self._bin_best = (device_s, y)
                self._cache = None

    def reset(self) -> None:
        """Forget every sample (the device restarted: its clock began again)."""
        with self._lock:
            self._bins.clear()
            self._bin_index = None
            self._bin_best = None
            self._samples = 0
            self._cache = None

    def estimate(self) -> ClockEstimate | None:
        """The current mapping, or ``None`` before the first sample."""
        with self._lock:
            if self._cache is not None:
                return self._cache
            points = list(self._bins)
            if self._bin_best is not None:
                points.append(self._bin_best)
            samples = self._samples
        if not points:
            return None
        d = np.array([p[0] for p in points])
        y = np.array([p[1] for p in points])
        if len(points) < 3 or float(d[-1] - d[0]) < 1.0:
            slope = 0.0
        else:
            slope = float(np.polyfit(d - d[0], y, 1)[0])
        resid = y - slope * d
        offset = float(resid.min())
        est = ClockEstimate(
            offset_s=offset,
            drift_ppm=slope * 1e6,
            samples=samples,
            span_s=float(d[-1] - d[0]),
            jitter_s=float(np.median(resid - offset)),
        )
        with self._lock:
            self._cache = est
        return est
