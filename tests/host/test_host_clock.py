"""Clock mapping: a known offset and drift are recovered from one-way delays."""

from __future__ import annotations

import numpy as np
import pytest

from host import ClockMapper


@pytest.mark.parametrize("drift_ppm", [-80.0, 0.0, 35.0])
def test_offset_and_drift_are_recovered(drift_ppm: float) -> None:
    rng = np.random.Generator(np.random.PCG64(7))
    offset = 1234.5
    min_delay = 0.0003
    mapper = ClockMapper()
    device_us = np.arange(0, 120_000_000, 5_000)  # 120 s at 200 Hz
    # Delays: a floor plus exponential queueing, with occasional long stalls.
    delays = min_delay + rng.exponential(0.002, device_us.size)
    delays[rng.random(device_us.size) < 0.01] += 0.05
    host = offset + device_us * 1e-6 * (1 + drift_ppm * 1e-6) + delays
    for d, h in zip(device_us.tolist(), host.tolist(), strict=True):
        mapper.add(int(d), float(h))
    est = mapper.estimate()
    assert est is not None
    assert est.samples == device_us.size
    assert est.drift_ppm == pytest.approx(drift_ppm, abs=3.0)
    # The envelope includes the link's floor delay: within 1 ms of offset + floor.
    assert est.offset_s == pytest.approx(offset + min_delay, abs=1e-3)
    mapped = np.array([est.to_host_s(d * 1e-6) for d in device_us.tolist()])
    assert np.all(mapped <= host + 1e-9)  # never later than an actual arrival
    assert est.to_device_s(est.to_host_s(42.0)) == pytest.approx(42.0, abs=1e-9)


def test_empty_and_reset() -> None:
    mapper = ClockMapper()
    assert mapper.estimate() is None
    mapper.add(1_000_000, 5.0)
    est = mapper.estimate()
    assert est is not None and est.offset_s == pytest.approx(4.0) and est.drift_ppm == 0.0
    mapper.reset()
    assert mapper.estimate() is None


def test_a_stale_backlog_at_open_does_not_pass_for_drift() -> None:
    """10 s of buffered poses read in 0.7 s after the port opens, then a live stream."""
    rng = np.random.Generator(np.random.PCG64(3))
    offset = 500.0
    mapper = ClockMapper()
    backlog = np.arange(0, 10_000_000, 1000)  # device µs, made before the host was there
    read_at = offset + 10.0 + np.linspace(0.0, 0.7, backlog.size)  # drained at ~14 kHz
    for d, h in zip(backlog.tolist(), read_at.tolist(), strict=True):
        mapper.add(int(d), float(h))
    live = np.arange(10_700_000, 16_000_000, 1000)
    delays = 0.0002 + rng.exponential(0.0005, live.size)
    for d, h in zip(live.tolist(), (offset + live * 1e-6 + delays).tolist(), strict=True):
        mapper.add(int(d), float(h))
    est = mapper.estimate()
    assert est is not None
    assert abs(est.drift_ppm) < 20.0
    assert est.offset_s == pytest.approx(offset + 0.0002, abs=1e-3)
