"""When ``opws simulate`` computes the world in a second process: a core is to spare when,
sampled now, one and a half cores are idle (not by the load average, which counts the
simulation's own last minute)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

import pytest

from firmware_model.rig import _simulate
from firmware_model.rig._simulate import IDLE_CORES_NEEDED, idle_cores, spare_core

_STAT = "cpu  {user} 0 {system} {idle} {iowait} 0 0 0 0 0\ncpu0 1 2 3 4 5 6 7 8 9 10\n"


def _ticking_stat(path: Path, samples: list[tuple[int, int, int, int]]) -> Callable[[float], None]:
    """Write a /proc/stat-like file of (user, system, idle, iowait) ticks: the first sample
    now; the returned sleep writes the next one."""
    lines = [_STAT.format(user=u, system=s, idle=i, iowait=w) for u, s, i, w in samples]
    path.write_text(lines[0])
    state = iter(lines[1:])

    def fake_sleep(_s: float) -> None:
        path.write_text(next(state))

    return fake_sleep


@pytest.mark.parametrize(
    ("busy_ticks", "idle_ticks", "expected_idle"),
    [(0, 200, 2.0), (100, 100, 1.0), (50, 150, 1.5), (200, 0, 0.0)],
)
def test_idle_cores_from_two_samples_of_the_cpu_times(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    busy_ticks: int,
    idle_ticks: int,
    expected_idle: float,
) -> None:
    stat = tmp_path / "stat"
    sleep = _ticking_stat(
        stat, [(1000, 500, 4000, 100), (1000 + busy_ticks, 500, 4000 + idle_ticks, 100)]
    )
    monkeypatch.setattr(_simulate.time, "sleep", sleep)
    monkeypatch.setattr(_simulate.os, "cpu_count", lambda: 2)
    assert idle_cores(path=str(stat)) == pytest.approx(expected_idle)


def test_idle_cores_is_none_without_cpu_times(tmp_path: Path) -> None:
    assert idle_cores(0.0, path=str(tmp_path / "missing")) is None
    (tmp_path / "garbage").write_text("intr 1 2 3\n")
    assert idle_cores(0.0, path=str(tmp_path / "garbage")) is None


@pytest.mark.pure_python  # (patches idle_cores, which compiled code calls directly)
def test_a_core_is_spare_by_what_is_idle_now_not_by_the_load_average(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(_simulate.os, "cpu_count", lambda: 2)
    monkeypatch.setattr(_simulate.os, "getloadavg", lambda: (1.3, 1.3, 1.3))  # our own minute
    monkeypatch.setattr(_simulate, "idle_cores", lambda: 1.9)
    assert spare_core()
    monkeypatch.setattr(_simulate, "idle_cores", lambda: IDLE_CORES_NEEDED - 0.1)
    assert not spare_core()
    # No CPU times to read: the load average decides.
    monkeypatch.setattr(_simulate, "idle_cores", lambda: None)
    assert not spare_core()
    monkeypatch.setattr(_simulate.os, "getloadavg", lambda: (0.4, 0.4, 0.4))
    assert spare_core()
    monkeypatch.setattr(_simulate.os, "cpu_count", lambda: 1)
    assert not spare_core()


def test_a_busy_core_on_this_machine_is_seen() -> None:
    """On Linux, a thread spinning while the sampler sleeps leaves at least a quarter of a core
    fewer idle than the machine has (a loaded machine leaves fewer still)."""
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            sum(range(10_000))

    worker = threading.Thread(target=spin)
    worker.start()
    try:
        idle = idle_cores(0.2)
    finally:
        stop.set()
        worker.join()
    if idle is None:
        pytest.skip("no /proc/stat on this system")
    assert idle <= (_simulate.os.cpu_count() or 1) - 0.25
